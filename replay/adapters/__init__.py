"""Decoders for other people's MCAP schemas (ROS 2, Foxglove) and inference of what they lack."""
