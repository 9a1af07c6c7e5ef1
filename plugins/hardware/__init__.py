"""First-party hardware plugins."""
