//! # wamdata-sample — `wamdata sample-data`
//!
//! Owns the sample generator: five sources written in their native on-disk layouts (EgoDex,
//! AgiBot World, RoboCOIN as LeRobot v2.1, DROID as RLDS TFRecords, InternData-A1 as LeRobot
//! v3.0), rendered scenes consistent with the recorded signals, planted defects at known frame
//! ranges, and `ground_truth.json` saying what cleaning must find.
