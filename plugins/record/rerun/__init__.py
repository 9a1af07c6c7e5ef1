"""The ``rerun`` plugin: one Rerun recording (``.rrd``) per episode, written from the lifecycle
hooks alone: the robot model and its planned motion, the camera's pose, images and depth, the
grounded boxes, the estimated poses, the grasp, gripper commands, every step's outcome and the
result. Open it with the Rerun viewer (``rerun episode.rrd``). Needs ``rerun-sdk``
(``pip install "cell-assembly[rerun]"``)."""
