"""Core of cell: data that flows between stages, stage contracts, hook specs, discovery,
configuration and the episode orchestrator."""
