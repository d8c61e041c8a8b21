"""Command modules of the ``fleetform`` CLI, one per stage; each exposes ``register(app)``."""
