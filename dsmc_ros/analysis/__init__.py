"""Analysis of recorded runs: a rosbag2 bag rebuilt into a run on the sample grid."""
