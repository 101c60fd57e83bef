"""Vehicle physics, environment, formation geometry and controllers: pure numerics, no I/O."""
