"""iknap-env: bandwidth-constrained observation sharing in multi-robot warehouse navigation."""
