"""The robot: iiwa 14 R820 with a Robotiq 2F-140 and an eye-in-hand D435i; model files and limits."""
