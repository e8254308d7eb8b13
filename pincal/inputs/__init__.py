"""What the user hands in, read and validated: a capture folder and its CSV files, a ROS bag, the
robot description. Bad input is refused here, naming its file, line and field."""
