"""rosbag2 / MCAP tools: read and write bags, offline replay, live playback, bag -> dataset."""
