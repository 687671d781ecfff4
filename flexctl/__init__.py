"""flexctl: planning and hierarchical MPC + PD control of a 6-DOF flexible-joint arm."""

__version__ = "0.1.0"
