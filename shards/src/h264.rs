//! H.264 canvas streams without a container: one elementary stream per *phase* of a segment
//! (frames `p, p + s, p + 2s, …` for video stride `s`), keyframes exactly every `gop` frames of
//! the phase, no B-frames (one packet per frame, decode order = presentation order), SPS/PPS
//! repeated before every keyframe so that any keyframe starts a decodable run. A clip window
//! takes every `s`-th frame, so it lies in one phase stream; reading it decodes from the
//! keyframe at or before its first frame to its last frame — its `T` frames plus at most
//! `gop − 1` before them.
//!
//! The codec side — the x264 encoder and the decoder of packet runs, with their FFmpeg set-up,
//! determinism flags and pixel conversion — lives in `wamdata_media::h264`, beside the other
//! FFmpeg code; this module names what the writer and the reader use.

pub use wamdata_media::h264::{PhaseEncoder, decode_run};
