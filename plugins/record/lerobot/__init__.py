"""The ``lerobot`` plugin: every episode appended, as it ends, to one dataset in LeRobot's format
(codebase version v3.0): per frame the arm's measured joints and gripper opening
(``observation.state``), the joint and gripper commands (``action``) and the eye-in-hand RGB
(``observation.images.wrist``, H.264 video), sampled at a fixed rate of simulated time; the
instruction is the episode's task. Needs ``pyarrow`` (``pip install "cell-assembly[lerobot]"``)
and a driver that reports its control cycles (the ``pybullet`` simulated cell)."""
