//! `tf.train.Example` (TensorFlow's `example.proto` / `feature.proto`) as prost messages
//! declared by hand: no build script, no protoc.
//!
//! The feature map is a `BTreeMap`, so a message encodes with its keys in sorted order: the
//! same features give the same bytes whatever order they were inserted in. (TensorFlow's own
//! serialiser does not promise any order; every reader accepts any.)

use std::collections::BTreeMap;

use prost::Message;

use crate::error::MediaError;

/// `message Example { Features features = 1; }`
#[derive(Clone, PartialEq, prost::Message)]
pub struct Example {
    /// The named features.
    #[prost(message, optional, tag = "1")]
    pub features: Option<Features>,
}

/// `message Features { map<string, Feature> feature = 1; }`
#[derive(Clone, PartialEq, prost::Message)]
pub struct Features {
    /// Feature name → value list, sorted by name.
    #[prost(btree_map = "string, message", tag = "1")]
    pub feature: BTreeMap<String, Feature>,
}

/// `message Feature { oneof kind { BytesList bytes_list = 1; FloatList float_list = 2;
/// Int64List int64_list = 3; } }`
#[derive(Clone, PartialEq, prost::Message)]
pub struct Feature {
    /// The value list; `None` for an empty feature.
    #[prost(oneof = "feature::Kind", tags = "1, 2, 3")]
    pub kind: Option<feature::Kind>,
}

/// The oneof of [`Feature`].
pub mod feature {
    /// Which list a [`Feature`](super::Feature) holds.
    #[derive(Clone, PartialEq, prost::Oneof)]
    pub enum Kind {
        /// `bytes_list = 1`
        #[prost(message, tag = "1")]
        BytesList(super::BytesList),
        /// `float_list = 2`
        #[prost(message, tag = "2")]
        FloatList(super::FloatList),
        /// `int64_list = 3`
        #[prost(message, tag = "3")]
        Int64List(super::Int64List),
    }
}

/// `message BytesList { repeated bytes value = 1; }`
#[derive(Clone, PartialEq, prost::Message)]
pub struct BytesList {
    /// The values.
    #[prost(bytes = "vec", repeated, tag = "1")]
    pub value: Vec<Vec<u8>>,
}

/// `message FloatList { repeated float value = 1 [packed = true]; }`
#[derive(Clone, PartialEq, prost::Message)]
pub struct FloatList {
    /// The values (encoded packed; unpacked input is accepted too).
    #[prost(float, repeated, packed = "true", tag = "1")]
    pub value: Vec<f32>,
}

/// `message Int64List { repeated int64 value = 1 [packed = true]; }`
#[derive(Clone, PartialEq, prost::Message)]
pub struct Int64List {
    /// The values (encoded packed; unpacked input is accepted too).
    #[prost(int64, repeated, packed = "true", tag = "1")]
    pub value: Vec<i64>,
}

impl Example {
    /// Decodes untrusted bytes; malformed input is an error, never a panic.
    pub fn parse(bytes: &[u8]) -> Result<Example, MediaError> {
        Ok(Example::decode(bytes)?)
    }

    /// The serialised message (deterministic: features sorted by name).
    pub fn to_bytes(&self) -> Vec<u8> {
        self.encode_to_vec()
    }

    /// The feature `key`, if present.
    pub fn feature(&self, key: &str) -> Option<&Feature> {
        self.features.as_ref()?.feature.get(key)
    }

    /// The feature names, sorted.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.features
            .iter()
            .flat_map(|f| f.feature.keys().map(String::as_str))
    }

    /// The values of `key` if it is a bytes list.
    pub fn get_bytes(&self, key: &str) -> Option<&[Vec<u8>]> {
        match self.feature(key)?.kind.as_ref()? {
            feature::Kind::BytesList(l) => Some(&l.value),
            _ => None,
        }
    }

    /// The values of `key` if it is a float list.
    pub fn get_floats(&self, key: &str) -> Option<&[f32]> {
        match self.feature(key)?.kind.as_ref()? {
            feature::Kind::FloatList(l) => Some(&l.value),
            _ => None,
        }
    }

    /// The values of `key` if it is an int64 list.
    pub fn get_ints(&self, key: &str) -> Option<&[i64]> {
        match self.feature(key)?.kind.as_ref()? {
            feature::Kind::Int64List(l) => Some(&l.value),
            _ => None,
        }
    }
}

/// Builds an [`Example`] feature by feature; a key given twice keeps the last value.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ExampleBuilder {
    features: BTreeMap<String, Feature>,
}

impl ExampleBuilder {
    /// An empty builder.
    pub fn new() -> Self {
        Self::default()
    }

    fn with(mut self, key: impl Into<String>, kind: feature::Kind) -> Self {
        self.features
            .insert(key.into(), Feature { kind: Some(kind) });
        self
    }

    /// Adds a bytes-list feature.
    pub fn bytes(self, key: impl Into<String>, values: Vec<Vec<u8>>) -> Self {
        self.with(key, feature::Kind::BytesList(BytesList { value: values }))
    }

    /// Adds a float-list feature.
    pub fn floats(self, key: impl Into<String>, values: Vec<f32>) -> Self {
        self.with(key, feature::Kind::FloatList(FloatList { value: values }))
    }

    /// Adds an int64-list feature.
    pub fn ints(self, key: impl Into<String>, values: Vec<i64>) -> Self {
        self.with(key, feature::Kind::Int64List(Int64List { value: values }))
    }

    /// The message.
    pub fn build(self) -> Example {
        Example {
            features: Some(Features {
                feature: self.features,
            }),
        }
    }

    /// The serialised message.
    pub fn encode_to_vec(self) -> Vec<u8> {
        self.build().encode_to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn round_trip_and_accessors() {
        let ex = ExampleBuilder::new()
            .bytes("image", vec![b"\x00\xffjpeg".to_vec(), Vec::new()])
            .floats("action", vec![0.5, -1.25, f32::MAX])
            .ints("frame", vec![0, -1, i64::MAX, i64::MIN])
            .build();
        let bytes = ex.to_bytes();
        let back = Example::parse(&bytes).unwrap();
        assert_eq!(back, ex);
        assert_eq!(
            back.get_bytes("image").unwrap(),
            &[b"\x00\xffjpeg".to_vec(), Vec::new()]
        );
        assert_eq!(back.get_floats("action").unwrap(), &[0.5, -1.25, f32::MAX]);
        assert_eq!(
            back.get_ints("frame").unwrap(),
            &[0, -1, i64::MAX, i64::MIN]
        );
        assert_eq!(back.get_floats("image"), None, "wrong kind");
        assert_eq!(back.get_ints("missing"), None);
        assert_eq!(
            back.keys().collect::<Vec<_>>(),
            ["action", "frame", "image"]
        );
    }

    #[test]
    fn bytes_do_not_depend_on_insertion_order() {
        let a = ExampleBuilder::new()
            .ints("z", vec![1])
            .floats("a", vec![2.0])
            .bytes("m", vec![b"x".to_vec()])
            .encode_to_vec();
        let b = ExampleBuilder::new()
            .bytes("m", vec![b"x".to_vec()])
            .ints("z", vec![1])
            .floats("a", vec![2.0])
            .encode_to_vec();
        assert_eq!(a, b);
    }

    /// The exact wire bytes of a small message, as protobuf's Python runtime writes them
    /// (packed floats, map entries as key=1 / value=2 sub-messages).
    #[test]
    fn wire_format_matches_protobuf() {
        let bytes = ExampleBuilder::new().floats("f", vec![1.0]).encode_to_vec();
        let expected: &[u8] = &[
            0x0a, 0x0f, // Example.features (field 1), 15 bytes
            0x0a, 0x0d, // Features.feature map entry (field 1), 13 bytes
            0x0a, 0x01, b'f', // entry key (field 1)
            0x12, 0x08, // entry value (field 2): Feature, 8 bytes
            0x12, 0x06, // Feature.float_list (field 2), 6 bytes
            0x0a, 0x04, 0x00, 0x00, 0x80, 0x3f, // packed value (field 1): 1.0f32
        ];
        assert_eq!(bytes, expected);
        // Unpacked floats (another writer's choice) decode too.
        let unpacked: &[u8] = &[
            0x0a, 0x13, 0x0a, 0x11, 0x0a, 0x01, b'f', 0x12, 0x0c, 0x12, 0x0a, 0x0d, 0x00, 0x00,
            0x80, 0x3f, 0x0d, 0x00, 0x00, 0x00, 0x40,
        ];
        let ex = Example::parse(unpacked).unwrap();
        assert_eq!(ex.get_floats("f").unwrap(), &[1.0, 2.0]);
    }

    #[test]
    fn malformed_bytes_are_errors() {
        let good = ExampleBuilder::new()
            .bytes("k", vec![vec![7; 40]])
            .encode_to_vec();
        for cut in 1..good.len() {
            assert!(Example::parse(&good[..cut]).is_err(), "cut at {cut}");
        }
        let e = Example::parse(&[0x0a, 0xff, 0xff, 0xff, 0xff, 0x0f]).unwrap_err();
        assert!(e.to_string().starts_with("invalid protobuf"), "{e}");
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
            let _ = Example::parse(&bytes);
        }

        #[test]
        fn builder_round_trips(
            ints in proptest::collection::vec(any::<i64>(), 0..20),
            floats in proptest::collection::vec(-1e6f32..1e6, 0..20),
            blobs in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..16), 0..5),
        ) {
            let ex = ExampleBuilder::new()
                .ints("i", ints.clone())
                .floats("f", floats.clone())
                .bytes("b", blobs.clone())
                .build();
            let back = Example::parse(&ex.to_bytes()).unwrap();
            prop_assert_eq!(back.get_ints("i").unwrap(), &ints[..]);
            prop_assert_eq!(back.get_floats("f").unwrap(), &floats[..]);
            prop_assert_eq!(back.get_bytes("b").unwrap(), &blobs[..]);
        }
    }
}
