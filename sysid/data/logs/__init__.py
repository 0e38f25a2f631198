"""Flight-log formats: readers and writers for MCAP, ROS bags, Motive CSV and CSV."""
