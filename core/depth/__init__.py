"""Depth-image geometry shared by stages: the support plane and box refinement."""
