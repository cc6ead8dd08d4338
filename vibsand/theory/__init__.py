"""What needs no PDE: the bouncing-ball drive, the linear (Floquet) theory, units."""
