"""AgileX PiPER arm model: one source of truth for kinematics, limits and dynamics parameters."""
