"""The fleet above the core: the simulated actor process and the launcher (docs/FLEET.md)."""
