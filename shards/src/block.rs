//! The segment block: how one stored segment of `n` frames is laid out inside a shard file
//! (docs/shard-format.md). All integers and floats little-endian; offsets relative to the start
//! of the block.
//!
//! ```text
//! frame table   (n + 1) × u64   offset of the j-th stored frame; entry n = end of the last = signals
//! frames        n encoded frames (JPEG files or H.264 packets), back to back, in storage order
//! action        n × 80 × f32    unified action per frame (physical units, masked slots 0)
//! state         n × 80 × f32    unified proprioceptive state per frame
//! action_mask   n × 80 × u8     1 = valid
//! state_mask    n × 80 × u8
//! ```
//!
//! Storage order with `P` phases (1 for JPEG, the video stride for H.264): phase 0's frames
//! `0, P, 2P, …`, then phase 1's `1, P + 1, …`, and so on ([`storage_index`]); with one phase it
//! is frame order.

use wamdata_manifests::action_space::ACTION_DIM;

/// Bytes of the signal arrays per frame.
pub const SIGNAL_BYTES_PER_FRAME: usize = ACTION_DIM * 4 * 2 + ACTION_DIM * 2;

/// The signals of the frames of one segment, in frame order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SegmentSignals {
    /// Action per frame.
    pub action: Vec<[f32; ACTION_DIM]>,
    /// State per frame.
    pub state: Vec<[f32; ACTION_DIM]>,
    /// Action validity per frame (0/1).
    pub action_mask: Vec<[u8; ACTION_DIM]>,
    /// State validity per frame (0/1).
    pub state_mask: Vec<[u8; ACTION_DIM]>,
}

/// Frames of a segment of `n` frames in phase `p` of `phases`.
pub fn phase_len(n: u64, phases: u64, p: u64) -> u64 {
    if p >= n { 0 } else { (n - p).div_ceil(phases) }
}

/// Storage position of frame `f` of a segment of `n` frames stored in `phases` phases.
pub fn storage_index(n: u64, phases: u64, f: u64) -> u64 {
    let p = f % phases;
    (0..p).map(|q| phase_len(n, phases, q)).sum::<u64>() + f / phases
}

/// Lays out a block (`frames`: the encoded frame payloads in storage order — H.264 packets or
/// JPEGs, by the frame codec); returns the bytes and the offset of the signal arrays inside it.
pub fn encode_block(frames: &[Vec<u8>], sig: &SegmentSignals) -> (Vec<u8>, u64) {
    let n = frames.len();
    let table_len = (n + 1) * 8;
    let payload_len: usize = frames.iter().map(Vec::len).sum();
    let mut out = Vec::with_capacity(table_len + payload_len + n * SIGNAL_BYTES_PER_FRAME);
    let mut off = table_len as u64;
    for j in frames {
        out.extend_from_slice(&off.to_le_bytes());
        off += j.len() as u64;
    }
    out.extend_from_slice(&off.to_le_bytes());
    for j in frames {
        out.extend_from_slice(j);
    }
    for rows in [&sig.action, &sig.state] {
        for r in rows {
            for v in r {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    for rows in [&sig.action_mask, &sig.state_mask] {
        for r in rows {
            out.extend_from_slice(r);
        }
    }
    (out, off)
}

/// Byte range (relative to the signal arrays' start) of frames `a..b` of a signal array.
/// `array` is 0 action, 1 state (f32), 2 action_mask, 3 state_mask (u8).
pub fn signal_range(n_frames: u64, array: u8, a: u64, b: u64) -> std::ops::Range<u64> {
    let f32_row = (ACTION_DIM * 4) as u64;
    let u8_row = ACTION_DIM as u64;
    let (base, row) = match array {
        0 => (0, f32_row),
        1 => (n_frames * f32_row, f32_row),
        2 => (2 * n_frames * f32_row, u8_row),
        _ => (2 * n_frames * f32_row + n_frames * u8_row, u8_row),
    };
    base + a * row..base + b * row
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_layout() {
        let frames = vec![vec![1u8, 2, 3], vec![4u8; 5]];
        let mut sig = SegmentSignals::default();
        for f in 0..2 {
            sig.action.push([f as f32; ACTION_DIM]);
            sig.state.push([10.0 + f as f32; ACTION_DIM]);
            sig.action_mask.push([1; ACTION_DIM]);
            sig.state_mask.push([0; ACTION_DIM]);
        }
        let (b, signals) = encode_block(&frames, &sig);
        assert_eq!(signals, 24 + 8);
        assert_eq!(&b[0..8], &24u64.to_le_bytes());
        assert_eq!(&b[8..16], &27u64.to_le_bytes());
        assert_eq!(&b[24..27], &[1, 2, 3]);
        assert_eq!(b.len(), 32 + 2 * SIGNAL_BYTES_PER_FRAME);
        let r = signal_range(2, 1, 1, 2);
        let s = signals as usize + r.start as usize;
        assert_eq!(&b[s..s + 4], &11f32.to_le_bytes());
        let r = signal_range(2, 3, 0, 2);
        assert_eq!(r.end as usize + signals as usize, b.len());
    }

    #[test]
    fn storage_order_is_phase_major() {
        // 10 frames, 4 phases: 0 4 8 | 1 5 9 | 2 6 | 3 7
        let order: Vec<u64> = (0..10).map(|f| storage_index(10, 4, f)).collect();
        assert_eq!(order, vec![0, 3, 6, 8, 1, 4, 7, 9, 2, 5]);
        assert_eq!(
            (0..10).map(|f| storage_index(10, 1, f)).collect::<Vec<_>>(),
            (0..10).collect::<Vec<_>>()
        );
        assert_eq!(phase_len(2, 4, 3), 0);
    }
}
