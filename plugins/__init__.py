"""First-party cell plugins; each registers through the ``cell.plugins`` entry-point group
exactly as a third-party plugin does."""
