"""The `iiwa` driver plugin: KUKA LBR iiwa 14 R820 over FRI 1.15 without ROS, and a Sunrise emulator."""
