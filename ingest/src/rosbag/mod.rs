//! ROS1 and ROS2 bags as sources: topic mapping, frame clock and alignment (being written).
