"""The lumped dynamics (6 DOF with the paper's two-mass spring): parameters, equations of
motion, solvers, events, sweeps."""
