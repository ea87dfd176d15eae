"""Navigation: the survey and inspection logic over odometry, referencing and recognition, and a
run from files to files."""
