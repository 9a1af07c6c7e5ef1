"""First-party grounding plugins."""
