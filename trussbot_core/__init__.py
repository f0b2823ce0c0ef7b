"""TrussBot core: stiffness model, geometry, analysis and simulator (pure numpy/scipy)."""
