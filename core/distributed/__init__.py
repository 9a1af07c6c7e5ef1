"""Running cell's batch jobs (dataset shards, evaluation episodes) on a Ray cluster."""
