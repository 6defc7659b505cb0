"""Time integrators for the equations of :mod:`valveid.dynamics.model`."""
