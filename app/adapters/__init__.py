"""Adapters to the world outside: services call them; the domain never does."""
