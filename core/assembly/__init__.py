"""Assembly actions between blocks and the relative transforms T_base_assembly."""
