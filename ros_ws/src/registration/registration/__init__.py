"""Image-to-patient registration: pivot calibration of a tracked pointer, paired-point rigid
registration, its predicted target registration error and outlier test, and the /registration node."""
