"""Shared core of Tether: errors, and the mathematics every service uses (pure numpy, no I/O)."""
