"""``lanpose``: the LanPose language-instructed 6D pose network (GDR-Net-style direct branch +
language-integrated assembly-pose branch). Importing this package is cheap: torch is imported by
the submodules that need it only."""
