"""First-party motion plugins."""
