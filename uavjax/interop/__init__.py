"""Glue to other libraries' APIs (brax's trainers); nothing in the core depends on it."""
