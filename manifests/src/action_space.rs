//! The unified 80-D action space (SPEC §3): fixed slot semantics shared by action and state.
//!
//! Layout: `[left arm: position 3 | rotation 6 | gripper 1 | hand 24][right arm: the same 34][reserved 12]`.
//! The table is data ([`slots`]), so the CLI (`wamdata schema action-space`), the stats and the card
//! all print the same thing.

use serde::Serialize;

/// Number of slots in the unified action (and state) vector.
pub const ACTION_DIM: usize = 80;
/// Slots per arm block: position 3 + rotation 6 + gripper 1 + hand 24.
pub const ARM_BLOCK_LEN: usize = 34;
/// First slot of the left-arm block.
pub const LEFT_ARM_START: usize = 0;
/// First slot of the right-arm block (single-arm sources fill this block, FORMATS.md §10 Q1).
pub const RIGHT_ARM_START: usize = 34;
/// First reserved, embodiment-specific slot.
pub const RESERVED_START: usize = 68;
/// Number of reserved, embodiment-specific slots.
pub const RESERVED_LEN: usize = 12;
/// Number of dexterous-hand slots per arm.
pub const HAND_LEN: usize = 24;
/// Version of the slot semantics; recorded in every schema that stores 80-D vectors.
pub const ACTION_SPACE_VERSION: &str = "wamdata-action-space/1";

/// Offsets of the parts inside an arm block.
const POSITION_OFFSET: usize = 0;
const ROTATION_OFFSET: usize = 3;
const GRIPPER_OFFSET: usize = 9;
const HAND_OFFSET: usize = 10;

/// Which block of the 80-D vector a slot belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Block {
    /// Slots 0–33.
    LeftArm,
    /// Slots 34–67.
    RightArm,
    /// Slots 68–79.
    Reserved,
}

/// Which part of a block a slot belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// End-effector position x, y, z in metres, in the source's robot base frame.
    Position,
    /// 6D rotation: first two columns of the rotation matrix, column-major.
    Rotation,
    /// Gripper closure in [0, 1], 0 = open, 1 = closed.
    Gripper,
    /// Dexterous hand DoF values in native order, left-aligned.
    Hand,
    /// Embodiment-specific channel declared per index map.
    Reserved,
}

impl Block {
    /// The first slot of an arm block; `None` for [`Block::Reserved`].
    pub fn arm_start(self) -> Option<usize> {
        match self {
            Block::LeftArm => Some(LEFT_ARM_START),
            Block::RightArm => Some(RIGHT_ARM_START),
            Block::Reserved => None,
        }
    }

    /// Stable lowercase name used in slot names and index-map targets (`left`, `right`, `reserved`).
    pub fn short_name(self) -> &'static str {
        match self {
            Block::LeftArm => "left",
            Block::RightArm => "right",
            Block::Reserved => "reserved",
        }
    }
}

impl Part {
    /// Number of slots of this part (per arm for arm parts, 12 for reserved).
    pub fn slot_count(self) -> usize {
        match self {
            Part::Position => 3,
            Part::Rotation => 6,
            Part::Gripper => 1,
            Part::Hand => HAND_LEN,
            Part::Reserved => RESERVED_LEN,
        }
    }

    /// Offset of this part inside its arm block (0 for reserved).
    fn offset(self) -> usize {
        match self {
            Part::Position => POSITION_OFFSET,
            Part::Rotation => ROTATION_OFFSET,
            Part::Gripper => GRIPPER_OFFSET,
            Part::Hand => HAND_OFFSET,
            Part::Reserved => 0,
        }
    }

    /// Stable lowercase name (`position`, `rotation`, `gripper`, `hand`, `reserved`).
    pub fn name(self) -> &'static str {
        match self {
            Part::Position => "position",
            Part::Rotation => "rotation",
            Part::Gripper => "gripper",
            Part::Hand => "hand",
            Part::Reserved => "reserved",
        }
    }
}

/// The first slot of `part` inside `block`. Panics on a reserved/arm mismatch, which is a
/// programming error (index maps are validated before they reach this).
pub fn part_start(block: Block, part: Part) -> usize {
    match (block, part) {
        (Block::Reserved, Part::Reserved) => RESERVED_START,
        (Block::Reserved, _) | (_, Part::Reserved) => {
            panic!("part {part:?} does not exist in block {block:?}")
        }
        (arm, p) => arm.arm_start().unwrap_or(0) + p.offset(),
    }
}

/// One slot of the unified space.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Slot {
    /// Index in 0..80.
    pub index: usize,
    /// The block the slot belongs to.
    pub block: Block,
    /// The part of the block.
    pub part: Part,
    /// Stable name, e.g. `left.pos.x`, `right.rot6.r10`, `left.hand.07`, `reserved.03`.
    pub name: String,
    /// Unit of the stored value.
    pub unit: &'static str,
    /// One-line meaning.
    pub meaning: &'static str,
}

const ROT6_NAMES: [&str; 6] = ["r00", "r10", "r20", "r01", "r11", "r21"];

/// The 80 slots in index order.
pub fn slots() -> Vec<Slot> {
    let mut out = Vec::with_capacity(ACTION_DIM);
    for block in [Block::LeftArm, Block::RightArm] {
        let side = block.short_name();
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            out.push(Slot {
                index: part_start(block, Part::Position) + i,
                block,
                part: Part::Position,
                name: format!("{side}.pos.{axis}"),
                unit: "m",
                meaning: "end-effector position in the source's robot base frame",
            });
        }
        for (i, r) in ROT6_NAMES.iter().enumerate() {
            out.push(Slot {
                index: part_start(block, Part::Rotation) + i,
                block,
                part: Part::Rotation,
                name: format!("{side}.rot6.{r}"),
                unit: "1",
                meaning: "rotation matrix element (first two columns, column-major)",
            });
        }
        out.push(Slot {
            index: part_start(block, Part::Gripper),
            block,
            part: Part::Gripper,
            name: format!("{side}.gripper"),
            unit: "closure [0,1]",
            meaning: "gripper closure, 0 = fully open, 1 = fully closed",
        });
        for i in 0..HAND_LEN {
            out.push(Slot {
                index: part_start(block, Part::Hand) + i,
                block,
                part: Part::Hand,
                name: format!("{side}.hand.{i:02}"),
                unit: "native",
                meaning: "dexterous hand DoF value in native order and units",
            });
        }
    }
    for i in 0..RESERVED_LEN {
        out.push(Slot {
            index: RESERVED_START + i,
            block: Block::Reserved,
            part: Part::Reserved,
            name: format!("reserved.{i:02}"),
            unit: "declared",
            meaning: "embodiment-specific channel declared by the index map",
        });
    }
    debug_assert_eq!(out.len(), ACTION_DIM);
    out
}

/// The 80-D validity mask: `true` exactly where a slot carries a mapped value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct SlotMask(u128);

impl SlotMask {
    /// No slot valid (egocentric episodes: action and state fully masked).
    pub const EMPTY: SlotMask = SlotMask(0);

    /// Marks `slot` valid. Panics if `slot >= 80`.
    pub fn set(&mut self, slot: usize) {
        assert!(slot < ACTION_DIM, "slot {slot} out of range");
        self.0 |= 1u128 << slot;
    }

    /// Whether `slot` is valid.
    pub fn get(&self, slot: usize) -> bool {
        slot < ACTION_DIM && (self.0 >> slot) & 1 == 1
    }

    /// Number of valid slots.
    pub fn count(&self) -> usize {
        self.0.count_ones() as usize
    }

    /// The valid slot indices in increasing order.
    pub fn indices(&self) -> impl Iterator<Item = usize> + '_ {
        (0..ACTION_DIM).filter(|&s| self.get(s))
    }

    /// The mask as 80 bytes of 0/1, the layout stored in signal tables and shards.
    pub fn to_bytes(&self) -> [u8; ACTION_DIM] {
        let mut out = [0u8; ACTION_DIM];
        for (s, o) in out.iter_mut().enumerate() {
            *o = u8::from(self.get(s));
        }
        out
    }

    /// The mask as a compact bit string of 80 characters (`1` = valid), slot 0 first.
    pub fn to_bit_string(&self) -> String {
        (0..ACTION_DIM)
            .map(|s| if self.get(s) { '1' } else { '0' })
            .collect()
    }

    /// The raw 128-bit value (bit `i` = slot `i`).
    pub fn bits(&self) -> u128 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_matches_spec_section_3() {
        let s = slots();
        assert_eq!(s.len(), 80);
        for (i, slot) in s.iter().enumerate() {
            assert_eq!(slot.index, i, "{}", slot.name);
        }
        assert_eq!(s[0].name, "left.pos.x");
        assert_eq!(s[2].name, "left.pos.z");
        assert_eq!(s[3].name, "left.rot6.r00");
        assert_eq!(s[8].name, "left.rot6.r21");
        assert_eq!(s[9].name, "left.gripper");
        assert_eq!(s[10].name, "left.hand.00");
        assert_eq!(s[33].name, "left.hand.23");
        assert_eq!(s[34].name, "right.pos.x");
        assert_eq!(s[37].name, "right.rot6.r00");
        assert_eq!(s[43].name, "right.gripper");
        assert_eq!(s[44].name, "right.hand.00");
        assert_eq!(s[67].name, "right.hand.23");
        assert_eq!(s[68].name, "reserved.00");
        assert_eq!(s[79].name, "reserved.11");
        let names: std::collections::BTreeSet<_> = s.iter().map(|x| x.name.clone()).collect();
        assert_eq!(names.len(), 80, "slot names are unique");
    }

    #[test]
    fn mask_bits() {
        let mut m = SlotMask::EMPTY;
        m.set(0);
        m.set(79);
        assert!(m.get(0) && m.get(79) && !m.get(1) && !m.get(80));
        assert_eq!(m.count(), 2);
        assert_eq!(m.indices().collect::<Vec<_>>(), vec![0, 79]);
        let b = m.to_bit_string();
        assert_eq!(b.len(), 80);
        assert!(b.starts_with('1') && b.ends_with('1'));
    }
}
