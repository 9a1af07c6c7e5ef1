"""Eye-in-hand calibration: ChArUco detection (:mod:`.charuco`), AX = XB solving with
OpenCV's methods (:mod:`.handeye`), calibration views and arm moves (:mod:`.views`), the
procedure through any driver (:mod:`.procedure`) and writing the result into the config
(:mod:`.config_write`)."""
