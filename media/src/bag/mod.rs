//! ROS bag containers and the messages robots log in them: ROS1 bag v2.0 ([`ros1`]); ROS2
//! rosbag2 (MCAP and sqlite3 storage) and the ROS1 / CDR message decoders are being added.

pub mod ros1;
