"""Test-only cell plugins: a tiny synthetic cell (coloured squares on a grey table) whose every
stage does real, simple computation, plus deliberately broken plugins."""
