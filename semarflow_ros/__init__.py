"""The product: the ROS 2 node `flow_node` and the `semarflow` command line."""
