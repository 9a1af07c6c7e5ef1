"""First-party pose plugins."""
