//! # wamdata-media — the byte-level codecs the sources use
//!
//! Owns encoding, decoding and probing of the third-party media and container formats that more
//! than one stage touches: video through FFmpeg (ffmpeg-next against the system libraries),
//! JPEG through the `image` crate, TFRecord framing with tf.train.Example messages (prost), and ROS
//! bags ([`bag`]: ROS1 `.bag`, rosbag2 MCAP and sqlite3) with the messages robots log in them.
//! No stage logic and no manifests: ingest probes, curate and shards decode, sample-data encodes.

pub mod bag;
mod error;
pub mod example;
pub mod frames;
pub mod h264;
pub mod jpeg;
pub mod tfrecord;
pub mod video;

pub use error::{MediaError, MediaErrorKind};
