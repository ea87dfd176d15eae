"""Stereo visual odometry (the paper's VNM): the ORB and block-matching front end, landmark
tracking and the pose solve."""
