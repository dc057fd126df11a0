"""Deployment: export of the chosen actor, numpy forward pass, flight on the MuJoCo C engine (no JAX)."""
