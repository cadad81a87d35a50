//! Decoding the messages robots log, from ROS1 serialisation or CDR, without the ROS libraries.
//!
//! Types: `sensor_msgs/JointState`, `geometry_msgs/PoseStamped`, `sensor_msgs/Image`,
//! `sensor_msgs/CompressedImage`, `tf2_msgs/TFMessage` (also ROS1 `tf/tfMessage`, the same
//! layout) and `std_msgs/String`, in either spelling (`pkg/Name`, `pkg/msg/Name`).
//!
//! - ROS1: little-endian, packed (no alignment), strings and variable arrays as a `u32` count
//!   then the elements; `std_msgs/Header` is `seq u32, stamp (u32 sec, u32 nsec), frame_id`.
//! - CDR (XCDR1, as ROS2 writes it): a 4-byte encapsulation header (`00 01` little-endian,
//!   `00 00` big-endian, then two option bytes), then fields aligned to their size relative to
//!   the byte after that header; strings as a `u32` length counting a final NUL; the ROS2
//!   Header is `stamp (int32 sec, uint32 nanosec), frame_id` (no seq).
//!
//! Every count and length is checked against the bytes left before anything is allocated for
//! it, so a hostile message costs at most its own size. Errors name the type, the field and the
//! byte offset in the payload.

use super::{Encoding, normalize_type};

/// A decoding failure: which type, which field, where in the payload, what.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{msg_type} ({encoding}): field '{field}' at payload byte {offset}: {kind}")]
pub struct MsgError {
    /// The message type being decoded.
    pub msg_type: String,
    /// The encoding.
    pub encoding: Encoding,
    /// The field being read (`header.frame_id`, `position`, `transforms[2].child_frame_id`).
    pub field: String,
    /// Byte offset in the payload (CDR: counting the encapsulation header).
    pub offset: usize,
    /// What is wrong.
    pub kind: MsgErrorKind,
}

/// What is wrong with a message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MsgErrorKind {
    /// A type this decoder does not know.
    #[error(
        "unsupported message type (decoded: sensor_msgs/JointState, geometry_msgs/PoseStamped, sensor_msgs/Image, sensor_msgs/CompressedImage, tf2_msgs/TFMessage, std_msgs/String)"
    )]
    UnsupportedType,
    /// A CDR encapsulation other than plain CDR (XCDR1) little- or big-endian.
    #[error("unsupported CDR encapsulation {0:#04x} {1:#04x} (plain CDR 00 00 / 00 01 is read)")]
    UnsupportedEncapsulation(u8, u8),
    /// The payload ends before the field.
    #[error("truncated: {needed} bytes needed, {left} left")]
    Truncated {
        /// Bytes needed.
        needed: u64,
        /// Bytes left.
        left: u64,
    },
    /// A count that the bytes left cannot hold.
    #[error("count {count} needs at least {needed} bytes, {left} left")]
    CountTooLarge {
        /// The declared count.
        count: u64,
        /// The least bytes that many elements take.
        needed: u64,
        /// Bytes left.
        left: u64,
    },
    /// A string that is not UTF-8.
    #[error("string is not UTF-8")]
    NotUtf8,
}

/// `std_msgs/Header`: the stamp in ns since the epoch and the frame; `seq` only in ROS1.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// The ROS1 sequence number (`None` in ROS2).
    pub seq: Option<u32>,
    /// The stamp, ns since the epoch (ROS2 seconds are signed).
    pub stamp_ns: i64,
    /// The coordinate frame.
    pub frame_id: String,
}

/// `sensor_msgs/JointState`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    /// The header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad or m).
    pub position: Vec<f64>,
    /// Velocities.
    pub velocity: Vec<f64>,
    /// Efforts.
    pub effort: Vec<f64>,
}

/// `geometry_msgs/Pose`: position and orientation quaternion **xyzw**.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// x, y, z.
    pub position: [f64; 3],
    /// x, y, z, w.
    pub orientation: [f64; 4],
}

/// `geometry_msgs/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseStamped {
    /// The header.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// `sensor_msgs/Image`: raw pixels, `height` rows of `step` bytes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Image {
    /// The header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`rgb8`, `bgr8`, `mono8`, `mono16`, ...).
    pub encoding: String,
    /// Whether multi-byte pixels are big-endian.
    pub is_bigendian: bool,
    /// Bytes per row.
    pub step: u32,
    /// The pixels.
    pub data: Vec<u8>,
}

/// `sensor_msgs/CompressedImage`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CompressedImage {
    /// The header.
    pub header: Header,
    /// The format text (`jpeg`, `png`, `rgb8; jpeg compressed bgr8`).
    pub format: String,
    /// The compressed bytes.
    pub data: Vec<u8>,
}

/// `geometry_msgs/Transform`: translation and rotation quaternion **xyzw**.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Transform {
    /// x, y, z.
    pub translation: [f64; 3],
    /// x, y, z, w.
    pub rotation: [f64; 4],
}

/// `geometry_msgs/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransformStamped {
    /// The header (the parent frame).
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The transform.
    pub transform: Transform,
}

/// `tf2_msgs/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// A decoded message of one of the supported types.
#[derive(Debug, Clone, PartialEq)]
pub enum RosMessage {
    /// `sensor_msgs/JointState`.
    JointState(JointState),
    /// `geometry_msgs/PoseStamped`.
    PoseStamped(PoseStamped),
    /// `sensor_msgs/Image`.
    Image(Image),
    /// `sensor_msgs/CompressedImage`.
    CompressedImage(CompressedImage),
    /// `tf2_msgs/TFMessage`.
    TfMessage(TfMessage),
    /// `std_msgs/String`.
    String(String),
}

impl RosMessage {
    /// The header, for the types that have one.
    pub fn header(&self) -> Option<&Header> {
        match self {
            RosMessage::JointState(m) => Some(&m.header),
            RosMessage::PoseStamped(m) => Some(&m.header),
            RosMessage::Image(m) => Some(&m.header),
            RosMessage::CompressedImage(m) => Some(&m.header),
            RosMessage::TfMessage(_) | RosMessage::String(_) => None,
        }
    }

    /// The normalised type name (`sensor_msgs/JointState`).
    pub fn type_name(&self) -> &'static str {
        match self {
            RosMessage::JointState(_) => JointState::TYPE,
            RosMessage::PoseStamped(_) => PoseStamped::TYPE,
            RosMessage::Image(_) => Image::TYPE,
            RosMessage::CompressedImage(_) => CompressedImage::TYPE,
            RosMessage::TfMessage(_) => TfMessage::TYPE,
            RosMessage::String(_) => STRING_TYPE,
        }
    }
}

const STRING_TYPE: &str = "std_msgs/String";

/// The normalised names of the types [`decode`] reads.
pub const SUPPORTED_TYPES: &[&str] = &[
    "sensor_msgs/JointState",
    "geometry_msgs/PoseStamped",
    "sensor_msgs/Image",
    "sensor_msgs/CompressedImage",
    "tf2_msgs/TFMessage",
    "std_msgs/String",
];

/// Whether [`decode`] reads this type (either spelling; `tf/tfMessage` too).
pub fn is_supported(msg_type: &str) -> bool {
    let n = normalize_type(msg_type);
    SUPPORTED_TYPES.contains(&n.as_str()) || n == "tf/tfMessage"
}

/// Decodes a message of `msg_type` (either spelling) serialised in `encoding`.
pub fn decode(msg_type: &str, encoding: Encoding, data: &[u8]) -> Result<RosMessage, MsgError> {
    match normalize_type(msg_type).as_str() {
        "sensor_msgs/JointState" => JointState::decode(encoding, data).map(RosMessage::JointState),
        "geometry_msgs/PoseStamped" => {
            PoseStamped::decode(encoding, data).map(RosMessage::PoseStamped)
        }
        "sensor_msgs/Image" => Image::decode(encoding, data).map(RosMessage::Image),
        "sensor_msgs/CompressedImage" => {
            CompressedImage::decode(encoding, data).map(RosMessage::CompressedImage)
        }
        "tf2_msgs/TFMessage" | "tf/tfMessage" => {
            TfMessage::decode(encoding, data).map(RosMessage::TfMessage)
        }
        "std_msgs/String" => {
            let mut r = Reader::new(STRING_TYPE, encoding, data)?;
            r.string("data").map(RosMessage::String)
        }
        _ => Err(MsgError {
            msg_type: msg_type.to_string(),
            encoding,
            field: String::new(),
            offset: 0,
            kind: MsgErrorKind::UnsupportedType,
        }),
    }
}

/// A message type with a decoder.
pub trait RosType: Sized {
    /// The normalised type name.
    const TYPE: &'static str;

    /// Reads the message from a reader standing at its start.
    fn read(r: &mut Reader<'_>) -> Result<Self, MsgError>;

    /// Decodes a whole payload.
    fn decode(encoding: Encoding, data: &[u8]) -> Result<Self, MsgError> {
        let mut r = Reader::new(Self::TYPE, encoding, data)?;
        Self::read(&mut r)
    }
}

/// A cursor over one serialised message (ROS1 or CDR), every read bounded by the bytes left.
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    /// Where CDR alignment counts from (after the encapsulation header); 0 for ROS1.
    origin: usize,
    big_endian: bool,
    encoding: Encoding,
    msg_type: &'static str,
    /// A prefix for field names (`transforms[3].`).
    prefix: String,
}

impl<'a> Reader<'a> {
    /// A reader at the start of a payload; for CDR, reads and checks the encapsulation header.
    pub fn new(
        msg_type: &'static str,
        encoding: Encoding,
        buf: &'a [u8],
    ) -> Result<Self, MsgError> {
        let mut r = Reader {
            buf,
            pos: 0,
            origin: 0,
            big_endian: false,
            encoding,
            msg_type,
            prefix: String::new(),
        };
        if encoding == Encoding::Cdr {
            let h = r.take(4, "(encapsulation header)")?;
            r.big_endian = match (h[0], h[1]) {
                (0, 1) => false,
                (0, 0) => true,
                (a, b) => {
                    return Err(r.err(
                        "(encapsulation header)",
                        MsgErrorKind::UnsupportedEncapsulation(a, b),
                    ));
                }
            };
            r.origin = 4;
        }
        Ok(r)
    }

    fn err(&self, field: &str, kind: MsgErrorKind) -> MsgError {
        MsgError {
            msg_type: self.msg_type.to_string(),
            encoding: self.encoding,
            field: format!("{}{field}", self.prefix),
            offset: self.pos,
            kind,
        }
    }

    fn left(&self) -> usize {
        self.buf.len() - self.pos
    }

    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8], MsgError> {
        if n > self.left() {
            return Err(self.err(
                field,
                MsgErrorKind::Truncated {
                    needed: n as u64,
                    left: self.left() as u64,
                },
            ));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// CDR: skips padding to a multiple of `n` from the origin. ROS1: nothing.
    fn align(&mut self, n: usize, field: &str) -> Result<(), MsgError> {
        if self.encoding == Encoding::Cdr {
            let pad = (n - (self.pos - self.origin) % n) % n;
            self.take(pad, field)?;
        }
        Ok(())
    }

    fn fixed<const N: usize>(&mut self, field: &str) -> Result<[u8; N], MsgError> {
        self.align(N, field)?;
        let s = self.take(N, field)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        if self.big_endian {
            a.reverse();
        }
        Ok(a)
    }

    /// A `uint8`.
    pub fn u8(&mut self, field: &str) -> Result<u8, MsgError> {
        Ok(self.take(1, field)?[0])
    }

    /// A `uint32`.
    pub fn u32(&mut self, field: &str) -> Result<u32, MsgError> {
        self.fixed::<4>(field).map(u32::from_le_bytes)
    }

    /// An `int32`.
    pub fn i32(&mut self, field: &str) -> Result<i32, MsgError> {
        self.fixed::<4>(field).map(i32::from_le_bytes)
    }

    /// A `float64`.
    pub fn f64(&mut self, field: &str) -> Result<f64, MsgError> {
        self.fixed::<8>(field).map(f64::from_le_bytes)
    }

    /// `n` consecutive `float64`s (a fixed-size array or a struct of doubles).
    pub fn f64s<const N: usize>(&mut self, field: &str) -> Result<[f64; N], MsgError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }

    /// A sequence count whose elements take at least `min_elem` bytes each: checked against
    /// the bytes left.
    pub fn count(&mut self, min_elem: usize, field: &str) -> Result<usize, MsgError> {
        let n = self.u32(field)? as u64;
        let needed = n.saturating_mul(min_elem as u64);
        if needed > self.left() as u64 {
            return Err(self.err(
                field,
                MsgErrorKind::CountTooLarge {
                    count: n,
                    needed,
                    left: self.left() as u64,
                },
            ));
        }
        Ok(n as usize)
    }

    /// A `string` (CDR: the length counts the final NUL, which is dropped).
    pub fn string(&mut self, field: &str) -> Result<String, MsgError> {
        let n = self.count(1, field)?;
        let mut s = self.take(n, field)?;
        if self.encoding == Encoding::Cdr
            && let [head @ .., 0] = s
        {
            s = head;
        }
        String::from_utf8(s.to_vec()).map_err(|_| {
            self.pos -= n;
            self.err(field, MsgErrorKind::NotUtf8)
        })
    }

    /// A `string[]`.
    pub fn strings(&mut self, field: &str) -> Result<Vec<String>, MsgError> {
        let n = self.count(4, field)?;
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            out.push(self.string(&format!("{field}[{i}]"))?);
        }
        Ok(out)
    }

    /// A `float64[]`.
    pub fn f64_seq(&mut self, field: &str) -> Result<Vec<f64>, MsgError> {
        let n = self.count(8, field)?;
        if n > 0 {
            self.align(8, field)?;
        }
        // the count was checked before the padding: check the bytes again
        let raw = self.take(n * 8, field)?;
        Ok(raw
            .chunks_exact(8)
            .map(|c| {
                let mut a: [u8; 8] = c.try_into().expect("chunks of 8");
                if self.big_endian {
                    a.reverse();
                }
                f64::from_le_bytes(a)
            })
            .collect())
    }

    /// A `uint8[]`.
    pub fn bytes(&mut self, field: &str) -> Result<Vec<u8>, MsgError> {
        let n = self.count(1, field)?;
        Ok(self.take(n, field)?.to_vec())
    }

    /// A `std_msgs/Header` (with `seq` in ROS1).
    pub fn header(&mut self) -> Result<Header, MsgError> {
        let seq = match self.encoding {
            Encoding::Ros1 => Some(self.u32("header.seq")?),
            Encoding::Cdr => None,
        };
        let stamp_ns = self.time("header.stamp")?;
        let frame_id = self.string("header.frame_id")?;
        Ok(Header {
            seq,
            stamp_ns,
            frame_id,
        })
    }

    /// A ROS time in ns: ROS1 `u32 sec, u32 nsec`; ROS2 `int32 sec, uint32 nanosec`.
    pub fn time(&mut self, field: &str) -> Result<i64, MsgError> {
        let sec = match self.encoding {
            Encoding::Ros1 => i64::from(self.u32(field)?),
            Encoding::Cdr => i64::from(self.i32(field)?),
        };
        let nsec = i64::from(self.u32(field)?);
        Ok(sec * 1_000_000_000 + nsec)
    }
}

impl RosType for JointState {
    const TYPE: &'static str = "sensor_msgs/JointState";

    fn read(r: &mut Reader<'_>) -> Result<Self, MsgError> {
        Ok(JointState {
            header: r.header()?,
            name: r.strings("name")?,
            position: r.f64_seq("position")?,
            velocity: r.f64_seq("velocity")?,
            effort: r.f64_seq("effort")?,
        })
    }
}

impl RosType for PoseStamped {
    const TYPE: &'static str = "geometry_msgs/PoseStamped";

    fn read(r: &mut Reader<'_>) -> Result<Self, MsgError> {
        Ok(PoseStamped {
            header: r.header()?,
            pose: Pose {
                position: r.f64s("pose.position")?,
                orientation: r.f64s("pose.orientation")?,
            },
        })
    }
}

impl RosType for Image {
    const TYPE: &'static str = "sensor_msgs/Image";

    fn read(r: &mut Reader<'_>) -> Result<Self, MsgError> {
        Ok(Image {
            header: r.header()?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            is_bigendian: r.u8("is_bigendian")? != 0,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        })
    }
}

impl RosType for CompressedImage {
    const TYPE: &'static str = "sensor_msgs/CompressedImage";

    fn read(r: &mut Reader<'_>) -> Result<Self, MsgError> {
        Ok(CompressedImage {
            header: r.header()?,
            format: r.string("format")?,
            data: r.bytes("data")?,
        })
    }
}

impl RosType for TfMessage {
    const TYPE: &'static str = "tf2_msgs/TFMessage";

    fn read(r: &mut Reader<'_>) -> Result<Self, MsgError> {
        // the least bytes a TransformStamped takes: stamp, two empty strings, seven doubles
        let n = r.count(8 + 4 + 4 + 56, "transforms")?;
        let mut transforms = Vec::with_capacity(n);
        for i in 0..n {
            r.prefix = format!("transforms[{i}].");
            let header = r.header()?;
            let child_frame_id = r.string("child_frame_id")?;
            let translation = r.f64s("transform.translation")?;
            let rotation = r.f64s("transform.rotation")?;
            transforms.push(TransformStamped {
                header,
                child_frame_id,
                transform: Transform {
                    translation,
                    rotation,
                },
            });
        }
        r.prefix.clear();
        Ok(TfMessage { transforms })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little writer for both encodings (CDR little-endian or big-endian).
    struct W {
        b: Vec<u8>,
        cdr: bool,
        big: bool,
    }

    impl W {
        fn new(enc: Encoding, big: bool) -> W {
            let cdr = enc == Encoding::Cdr;
            let b = if cdr {
                vec![0, u8::from(!big), 0, 0]
            } else {
                Vec::new()
            };
            W { b, cdr, big }
        }
        fn align(&mut self, n: usize) {
            if self.cdr {
                while !(self.b.len() - 4).is_multiple_of(n) {
                    self.b.push(0);
                }
            }
        }
        fn put(&mut self, mut v: Vec<u8>) {
            self.align(v.len());
            if self.big {
                v.reverse();
            }
            self.b.extend(v);
        }
        fn u32(&mut self, v: u32) {
            self.put(v.to_le_bytes().to_vec());
        }
        fn f64(&mut self, v: f64) {
            self.put(v.to_le_bytes().to_vec());
        }
        fn string(&mut self, s: &str) {
            let n = s.len() + usize::from(self.cdr);
            self.u32(n as u32);
            self.b.extend(s.as_bytes());
            if self.cdr {
                self.b.push(0);
            }
        }
        fn header(&mut self, seq: u32, sec: u32, nsec: u32, frame: &str) {
            if !self.cdr {
                self.u32(seq);
            }
            self.u32(sec);
            self.u32(nsec);
            self.string(frame);
        }
        fn f64_seq(&mut self, v: &[f64]) {
            self.u32(v.len() as u32);
            for &x in v {
                self.f64(x);
            }
        }
    }

    fn joint_state(enc: Encoding, big: bool) -> Vec<u8> {
        let mut w = W::new(enc, big);
        w.header(7, 100, 250, "base");
        w.u32(2);
        w.string("j1");
        w.string("joint_two");
        w.f64_seq(&[0.5, -1.25]);
        w.f64_seq(&[0.1, 0.2]);
        w.f64_seq(&[]);
        w.b
    }

    #[test]
    fn joint_states_decode_in_every_encoding() {
        for (enc, big) in [
            (Encoding::Ros1, false),
            (Encoding::Cdr, false),
            (Encoding::Cdr, true),
        ] {
            let b = joint_state(enc, big);
            let m = JointState::decode(enc, &b).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(m.header.seq, (enc == Encoding::Ros1).then_some(7));
            assert_eq!(m.header.stamp_ns, 100_000_000_250);
            assert_eq!(m.header.frame_id, "base");
            assert_eq!(m.name, ["j1", "joint_two"]);
            assert_eq!(m.position, [0.5, -1.25]);
            assert_eq!(m.velocity, [0.1, 0.2]);
            assert!(m.effort.is_empty());
            // every cut is an error naming a field, never a panic
            for cut in 0..b.len() {
                let e = JointState::decode(enc, &b[..cut]).unwrap_err();
                assert!(!e.field.is_empty() || cut < 4, "{e}");
            }
        }
    }

    #[test]
    fn cdr_alignment_counts_from_after_the_encapsulation_header() {
        // header "base" (4+4+4+5 = 17 bytes), then the name count at 20 (aligned to 4): the
        // first double of position is aligned to 8 from the origin
        let b = joint_state(Encoding::Cdr, false);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        let stamp_sec = u32::from_le_bytes(b[4..8].try_into().unwrap());
        assert_eq!(stamp_sec, 100);
        let m = decode("sensor_msgs/msg/JointState", Encoding::Cdr, &b).unwrap();
        assert_eq!(m.type_name(), "sensor_msgs/JointState");
    }

    #[test]
    fn hostile_counts_and_unknown_types_are_errors() {
        let mut w = W::new(Encoding::Ros1, false);
        w.header(0, 0, 0, "");
        w.u32(u32::MAX); // name count
        let e = JointState::decode(Encoding::Ros1, &w.b).unwrap_err();
        assert!(matches!(e.kind, MsgErrorKind::CountTooLarge { .. }), "{e}");
        assert_eq!(e.field, "name");
        let e = decode("sensor_msgs/msg/Imu", Encoding::Cdr, &[0, 1, 0, 0]).unwrap_err();
        assert_eq!(e.kind, MsgErrorKind::UnsupportedType);
        assert!(e.to_string().contains("sensor_msgs/msg/Imu"), "{e}");
        let e = decode("std_msgs/String", Encoding::Cdr, &[0, 3, 0, 0]).unwrap_err();
        assert!(
            matches!(e.kind, MsgErrorKind::UnsupportedEncapsulation(0, 3)),
            "{e}"
        );
        let mut w = W::new(Encoding::Ros1, false);
        w.u32(2);
        w.b.extend([0xff, 0xfe]);
        let e = decode("std_msgs/String", Encoding::Ros1, &w.b).unwrap_err();
        assert_eq!(e.kind, MsgErrorKind::NotUtf8);
        assert_eq!(e.offset, 4);
    }

    #[test]
    fn tf_messages_and_poses_decode() {
        for enc in [Encoding::Ros1, Encoding::Cdr] {
            let mut w = W::new(enc, false);
            w.u32(2);
            for i in 0..2 {
                w.header(i, 5, 6, "world");
                w.string(&format!("link{i}"));
                for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
                    w.f64(v + f64::from(i));
                }
            }
            let m = TfMessage::decode(enc, &w.b).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(m.transforms.len(), 2);
            assert_eq!(m.transforms[1].child_frame_id, "link1");
            assert_eq!(m.transforms[1].transform.translation, [2.0, 3.0, 4.0]);
            assert_eq!(m.transforms[0].transform.rotation, [0.0, 0.0, 0.0, 1.0]);
            assert_eq!(m.transforms[0].header.stamp_ns, 5_000_000_006);
            let e = TfMessage::decode(enc, &w.b[..w.b.len() - 3]).unwrap_err();
            assert!(e.field.starts_with("transforms[1]."), "{e}");
            let mut w = W::new(enc, false);
            w.header(1, 2, 3, "map");
            for v in [0.1, 0.2, 0.3, 0.0, 0.6, 0.0, 0.6] {
                w.f64(v);
            }
            let p = PoseStamped::decode(enc, &w.b).unwrap();
            assert_eq!(p.pose.position, [0.1, 0.2, 0.3]);
            assert_eq!(p.pose.orientation, [0.0, 0.6, 0.0, 0.6]);
        }
    }
}
