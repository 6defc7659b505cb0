"""The 6-DOF lumped dynamics: parameters, equations of motion, solvers, events, sweeps."""
