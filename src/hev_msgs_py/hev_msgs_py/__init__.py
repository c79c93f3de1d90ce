"""Message schemas carried on std_msgs, topic names and QoS profiles (ROS-free core).

Modules (import them directly; this package imports nothing on its own):

* :mod:`hev_msgs_py.schemas` - schemas, records, ``encode``/``decode``, ``Mode`` (numpy only);
* :mod:`hev_msgs_py.errors` - ``SchemaError`` and its subclasses;
* :mod:`hev_msgs_py.topics` - topic names under a namespace and the topic table (ROS-free);
* :mod:`hev_msgs_py.convert` - records <-> ``std_msgs`` messages (std_msgs, no rclpy);
* :mod:`hev_msgs_py.qos` - QoS profiles (rclpy.qos).
"""
