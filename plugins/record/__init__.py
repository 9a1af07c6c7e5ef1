"""Recorder plugins: observers of the episode lifecycle hooks that write what an episode did to
files other tools open (no stage of their own)."""
