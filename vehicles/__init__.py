"""Vehicle physics, environment, formation geometry and controllers: pure numerics, no I/O."""

from vehicles import _compiled_cache

_compiled_cache.configure()  # before any module of the package imports numba
