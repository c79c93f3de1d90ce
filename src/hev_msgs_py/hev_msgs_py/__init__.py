"""Message schemas carried on std_msgs, topic names and QoS profiles (ROS-free core)."""
