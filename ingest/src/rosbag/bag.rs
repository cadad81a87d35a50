//! The bag as this reader sees it, on top of `wamdata_media::bag`: the topics with their message
//! shapes ([`MsgKind`]), and one pass over the mapped topics in a log-time range that keeps the
//! image topics' times and the signal topics' decoded messages ([`Contents`]). Every failure is
//! a [`BagFault`]: the reject reason, the field (topic) and a message.

use std::collections::BTreeMap;
use std::path::Path;

use wamdata_manifests::reason::Reason;
use wamdata_media::bag::{self as media, BagError, BagErrorKind, MessageFilter, RosMessage};

use super::align::Window;

/// Why a bag (or one of its topics) cannot be read.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct BagFault {
    pub reason: Reason,
    pub field: String,
    pub message: String,
}

impl BagFault {
    pub(crate) fn new(reason: Reason, field: &str, message: String) -> BagFault {
        BagFault {
            reason,
            field: field.to_string(),
            message,
        }
    }

    /// A mapped topic the bag does not have.
    pub(crate) fn missing_topic(topic: &str, what: &str, bag: &Bag) -> BagFault {
        BagFault::new(
            Reason::MissingField,
            topic,
            format!(
                "the {what} topic is not in the bag (its topics: {})",
                bag.inner
                    .topics()
                    .iter()
                    .map(|t| t.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )
    }

    /// The fault of a container or decoding error.
    pub(crate) fn of(e: &BagError, field: &str) -> BagFault {
        let reason = match &e.kind {
            BagErrorKind::Truncated { .. } => Reason::TruncatedFile,
            BagErrorKind::TooLong { .. } | BagErrorKind::RecordPastChunk { .. } => {
                Reason::AbsurdSize
            }
            BagErrorKind::UnsupportedCompression(_)
            | BagErrorKind::UnsupportedVersion(_)
            | BagErrorKind::UnknownStorage(_) => Reason::UnsupportedType,
            BagErrorKind::BadCompression { .. }
            | BagErrorKind::BadCrc { .. }
            | BagErrorKind::ChunkSize { .. }
            | BagErrorKind::IndexMismatch(_) => Reason::BadChecksum,
            BagErrorKind::Metadata(_) => Reason::InvalidMetadata,
            BagErrorKind::NoSuchTopic { .. } => Reason::MissingField,
            BagErrorKind::Message(m) => match m.kind {
                media::MsgErrorKind::UnsupportedType => Reason::UnsupportedType,
                _ => Reason::SchemaMismatch,
            },
            BagErrorKind::Image(_) => Reason::UnprobeableVideo,
            BagErrorKind::Io(m) if m.contains("No such file") => Reason::MissingFile,
            _ => Reason::UnreadableTable,
        };
        BagFault::new(reason, field, e.to_string())
    }
}

/// The message shapes the mapping reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum MsgKind {
    /// sensor_msgs/Image or sensor_msgs/CompressedImage.
    Image,
    /// sensor_msgs/JointState.
    JointState,
    /// geometry_msgs/PoseStamped.
    Pose,
    /// tf2_msgs/TFMessage.
    Tf,
    /// std_msgs/String.
    Text,
}

impl MsgKind {
    fn of(ty: &str) -> Option<MsgKind> {
        Some(match media::normalize_type(ty).as_str() {
            "sensor_msgs/Image" | "sensor_msgs/CompressedImage" => MsgKind::Image,
            "sensor_msgs/JointState" => MsgKind::JointState,
            "geometry_msgs/PoseStamped" => MsgKind::Pose,
            "tf2_msgs/TFMessage" | "tf/tfMessage" => MsgKind::Tf,
            "std_msgs/String" => MsgKind::Text,
            _ => return None,
        })
    }

    fn name(self) -> &'static str {
        match self {
            MsgKind::Image => "sensor_msgs/Image or sensor_msgs/CompressedImage",
            MsgKind::JointState => "sensor_msgs/JointState",
            MsgKind::Pose => "geometry_msgs/PoseStamped",
            MsgKind::Tf => "tf2_msgs/TFMessage",
            MsgKind::Text => "std_msgs/String",
        }
    }
}

/// An image message's times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Stamped {
    pub log_ns: i64,
    /// The header stamp.
    pub stamp_ns: Option<i64>,
}

/// A decoded signal message with its log time.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Logged {
    pub log_ns: i64,
    pub msg: RosMessage,
}

/// What the first image of a camera says.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Probe {
    pub width: u32,
    pub height: u32,
    pub codec: String,
}

/// What one pass over the mapped topics found.
#[derive(Debug, Default)]
pub(crate) struct Contents {
    /// Image topics: every message's times, log order.
    pub images: BTreeMap<String, Vec<Stamped>>,
    /// Other topics: decoded messages, log order.
    pub messages: BTreeMap<String, Vec<Logged>>,
}

impl Contents {
    /// The times of an image topic.
    pub(crate) fn images(&self, topic: &str) -> &[Stamped] {
        self.images.get(topic).map_or(&[], Vec::as_slice)
    }

    /// The messages of a topic.
    pub(crate) fn messages(&self, topic: &str) -> &[Logged] {
        self.messages.get(topic).map_or(&[], Vec::as_slice)
    }
}

fn to_i64(t: u64) -> i64 {
    i64::try_from(t).unwrap_or(i64::MAX)
}

/// An opened bag.
pub(crate) struct Bag {
    inner: media::Bag,
}

impl Bag {
    /// Opens the bag at `path`; a bag whose scan found damage is a fault too.
    pub(crate) fn open(path: &Path) -> Result<Bag, BagFault> {
        let inner = media::Bag::open(path).map_err(|e| BagFault::of(&e, "<file>"))?;
        if let Some(e) = inner.damage() {
            return Err(BagFault::of(e, "<file>"));
        }
        Ok(Bag { inner })
    }

    /// The path the camera references name (the file, or the rosbag2 directory).
    pub(crate) fn uri(&self) -> &Path {
        self.inner.path()
    }

    /// `rosbag1`, `mcap` or `sqlite3`.
    pub(crate) fn container(&self) -> &'static str {
        self.inner.container().code()
    }

    /// Whether the bag has `topic`.
    pub(crate) fn has_topic(&self, topic: &str) -> bool {
        self.inner.topic(topic).is_some()
    }

    /// Checks that `topic` exists and has one of `kinds`.
    pub(crate) fn expect_kind(
        &self,
        topic: &str,
        what: &str,
        kinds: &[MsgKind],
    ) -> Result<(), BagFault> {
        let t = self
            .inner
            .topic(topic)
            .ok_or_else(|| BagFault::missing_topic(topic, what, self))?;
        match MsgKind::of(t.msg_type.as_str()) {
            Some(k) if kinds.contains(&k) => Ok(()),
            _ => Err(BagFault::new(
                Reason::UnsupportedType,
                topic,
                format!(
                    "the {what} topic has type '{}'; {} expected",
                    t.msg_type,
                    kinds
                        .iter()
                        .map(|k| k.name())
                        .collect::<Vec<_>>()
                        .join(" or ")
                ),
            )),
        }
    }

    /// The log times of `topic`'s messages, in file order.
    pub(crate) fn log_times(&self, topic: &str) -> Result<Vec<i64>, BagFault> {
        let filter = MessageFilter::all().topic(topic);
        let mut out = Vec::new();
        for m in self
            .inner
            .messages(&filter)
            .map_err(|e| BagFault::of(&e, topic))?
        {
            let m = m.map_err(|e| BagFault::of(&e, topic))?;
            out.push(to_i64(m.log_time_ns));
        }
        Ok(out)
    }

    /// One pass over `topics` in `range` (log time): image topics keep their times, the others
    /// their decoded messages. Sorted by log time (stable) per topic.
    pub(crate) fn read(&self, topics: &[&str], range: Window) -> Result<Contents, BagFault> {
        let mut filter = MessageFilter::all().topics(topics.iter().copied());
        if let Some(s) = range.start_ns {
            filter = filter.starting_at(u64::try_from(s).unwrap_or(0));
        }
        if let Some(e) = range.end_ns {
            filter = filter.ending_before(u64::try_from(e).unwrap_or(0));
        }
        let mut out = Contents::default();
        let images: Vec<bool> = self
            .inner
            .topics()
            .iter()
            .map(|t| MsgKind::of(t.msg_type.as_str()) == Some(MsgKind::Image))
            .collect();
        let stream = self
            .inner
            .messages(&filter)
            .map_err(|e| BagFault::of(&e, "<file>"))?;
        for m in stream {
            let m = m.map_err(|e| BagFault::of(&e, "<file>"))?;
            let topic = m.topic.to_string();
            let decoded = self.inner.decode(&m).map_err(|e| {
                let e = BagError::new(media::Location::File, BagErrorKind::Message(e));
                let mut f = BagFault::of(&e, &topic);
                f.message = format!(
                    "the message logged at {} ns does not decode: {}",
                    m.log_time_ns, f.message
                );
                f
            })?;
            let log_ns = to_i64(m.log_time_ns);
            if images.get(m.topic_idx).copied().unwrap_or(false) {
                out.images.entry(topic).or_default().push(Stamped {
                    log_ns,
                    stamp_ns: decoded.header().map(|h| h.stamp_ns),
                });
            } else {
                out.messages.entry(topic).or_default().push(Logged {
                    log_ns,
                    msg: decoded,
                });
            }
        }
        for v in out.images.values_mut() {
            v.sort_by_key(|m| m.log_ns);
        }
        for v in out.messages.values_mut() {
            v.sort_by_key(|m| m.log_ns);
        }
        Ok(out)
    }

    /// Decodes the first image of `topic` logged at or after `at` and reports its size and
    /// codec.
    pub(crate) fn probe_image(&self, topic: &str, at: i64) -> Result<Probe, BagFault> {
        let at = u64::try_from(at).unwrap_or(0);
        let mut frames = media::ImageFrames::new(self.inner.clone(), topic, Some((at, u64::MAX)))
            .map_err(|e| BagFault::of(&e, topic))?;
        match frames.next() {
            Some(Ok(f)) => Ok(Probe {
                width: f.width,
                height: f.height,
                codec: f.codec,
            }),
            Some(Err(e)) => {
                let mut f = BagFault::of(&e, topic);
                f.reason = Reason::UnprobeableVideo;
                Err(f)
            }
            None => Err(BagFault::new(
                Reason::UnprobeableVideo,
                topic,
                format!("no image logged at or after {at} ns"),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reason_of(kind: BagErrorKind) -> Reason {
        BagFault::of(&BagError::new(media::Location::Byte(43), kind), "<file>").reason
    }

    /// The MCAP damage `wamdata_media::bag` tells apart gets its own reason, not the catch-all.
    #[test]
    fn mcap_damage_gets_its_reason() {
        assert_eq!(
            reason_of(BagErrorKind::Truncated {
                what: "an MCAP chunk",
                needed: 9599,
                got: 8320
            }),
            Reason::TruncatedFile
        );
        assert_eq!(
            reason_of(BagErrorKind::BadCrc {
                what: "MCAP chunk",
                stored: 1,
                computed: 2
            }),
            Reason::BadChecksum
        );
        assert_eq!(
            reason_of(BagErrorKind::RecordPastChunk {
                chunk_at: 43,
                len: 1147,
                left: 123
            }),
            Reason::AbsurdSize
        );
        assert_eq!(
            reason_of(BagErrorKind::Mcap("Bad magic number".into())),
            Reason::UnreadableTable
        );
        let f = BagFault::of(
            &BagError::new(
                media::Location::Byte(43),
                BagErrorKind::BadCrc {
                    what: "MCAP chunk",
                    stored: 0x48a5_48d6,
                    computed: 0x5fd3_e4a0,
                },
            )
            .in_file(Path::new("/bags/x/x.mcap")),
            "<file>",
        );
        assert_eq!(
            f.message,
            "/bags/x/x.mcap: at byte 43: MCAP chunk CRC mismatch: the file stores 0x48a548d6, \
             the data gives 0x5fd3e4a0"
        );
    }
}
