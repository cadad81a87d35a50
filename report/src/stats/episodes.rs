//! Statistics of an episode manifest (`episodes.parquet`, and `signals/` when asked): frames and
//! hours at the native and the target rate, episode length, cameras, resolutions, codecs,
//! language; the signal tables through [`super::signals`].

use rayon::prelude::*;
use wamdata_manifests::episode::{EPISODES_FILE, EPISODES_TABLE};
use wamdata_manifests::progress::Progress;
use wamdata_manifests::projection::{
    Float64Array, Int32Array, Int64Array, ProjectedBatch, ProjectedReader, RecordBatch, StringArray,
};
use wamdata_manifests::rejects::{REJECTS_FILE, REJECTS_TABLE};
use wamdata_manifests::store::Location;
use wamdata_manifests::table::TableError;

use super::cells::{self, Cell, Cells, MediaAcc};
use super::curated::decode_all;
use super::report::{
    InputKind, Rejects, STATS_FORMAT, STATS_FORMAT_VERSION, SignalSection, SignalStatus,
    StatsReport,
};
use super::signals::{self, SignalJob};
use super::{Options, SIGNALS_AUTO_LIMIT, SignalsPolicy};

/// The columns every episode report decodes.
const COLUMNS: [&str; 12] = [
    "source",
    "sub_dataset",
    "embodiment",
    "native_fps",
    "target_fps",
    "num_frames",
    "num_target_frames",
    "language",
    "cameras.role",
    "cameras.codec",
    "cameras.width",
    "cameras.height",
];

/// The decoded columns of one batch.
struct Batch {
    rows: usize,
    source: StringArray,
    sub_dataset: StringArray,
    embodiment: StringArray,
    native_fps: Float64Array,
    target_fps: Float64Array,
    num_frames: Int64Array,
    num_target_frames: Int64Array,
    language: StringArray,
    cam_offsets: Vec<usize>,
    cam_role: StringArray,
    cam_codec: StringArray,
    cam_width: Int32Array,
    cam_height: Int32Array,
    signals_uri: Option<StringArray>,
}

impl Batch {
    fn decode(batch: &RecordBatch, file: &str, with_signals: bool) -> Result<Batch, TableError> {
        let b = ProjectedBatch::new(batch, file);
        let cams = b.list("cameras")?;
        Ok(Batch {
            rows: b.num_rows(),
            source: b.utf8("source")?,
            sub_dataset: b.utf8("sub_dataset")?,
            embodiment: b.utf8("embodiment")?,
            native_fps: b.float64("native_fps")?,
            target_fps: b.float64("target_fps")?,
            num_frames: b.int64("num_frames")?,
            num_target_frames: b.int64("num_target_frames")?,
            language: b.utf8("language")?,
            cam_offsets: (0..=b.num_rows())
                .map(|r| {
                    if r < b.num_rows() {
                        cams.range(r).start
                    } else {
                        cams.len()
                    }
                })
                .collect(),
            cam_role: cams.utf8("role")?,
            cam_codec: cams.utf8("codec")?,
            cam_width: cams.int32("width")?,
            cam_height: cams.int32("height")?,
            signals_uri: if with_signals {
                Some(b.utf8("signals_uri")?)
            } else {
                None
            },
        })
    }

    fn key(&self, row: usize) -> cells::CellKey<'_> {
        (
            self.source.value(row),
            self.sub_dataset.value(row),
            self.embodiment.value(row),
        )
    }

    /// The cells of this batch; a negative count is an error naming the file and row.
    fn cells(&self, file: &str) -> anyhow::Result<Cells<'_>> {
        let mut out = Cells::default();
        for row in 0..self.rows {
            let count = |v: i64, column: &str| {
                u64::try_from(v).map_err(|_| {
                    anyhow::anyhow!(
                        "{file}: column '{column}' is negative ({v}) in a row of source '{}'",
                        self.source.value(row)
                    )
                })
            };
            let native = count(self.num_frames.value(row), "num_frames")?;
            let target = count(self.num_target_frames.value(row), "num_target_frames")?;
            let cell: &mut Cell<'_> = out.entry(self.key(row)).or_default();
            cell.add_episode(
                Some((native, self.native_fps.value(row))),
                target,
                self.target_fps.value(row),
            );
            let media = cell.media.get_or_insert_with(MediaAcc::default);
            let (first, last) = (self.cam_offsets[row], self.cam_offsets[row + 1]);
            let mut roles: Vec<&str> = Vec::with_capacity(last - first);
            for j in first..last {
                media.streams += 1;
                *media
                    .resolutions
                    .entry((self.cam_width.value(j), self.cam_height.value(j)))
                    .or_default() += 1;
                *media.codecs.entry(self.cam_codec.value(j)).or_default() += 1;
                let role = self.cam_role.value(j);
                if !roles.contains(&role) {
                    roles.push(role);
                    *media.roles.entry(role).or_default() += 1;
                }
            }
            let lang = self.language.value(row);
            if lang.trim().is_empty() {
                media.empty_language += 1;
            } else {
                media.languages.insert(lang);
            }
        }
        Ok(out)
    }
}

/// The report of the episode manifest in `dir`.
pub(super) fn collect(
    dir: &Location,
    options: &Options,
    progress: &dyn Progress,
) -> anyhow::Result<StatsReport> {
    let loc = dir.join(EPISODES_FILE)?;
    let bytes = loc.read()?;
    let file = loc.uri().to_string();
    let probe = ProjectedReader::open(bytes.clone(), EPISODES_TABLE, &file, &COLUMNS)?;
    let n = probe.num_rows();
    let (with_signals, note) = match options.signals {
        SignalsPolicy::Always => (true, String::new()),
        SignalsPolicy::Never => (false, "not read (--no-signals)".to_string()),
        SignalsPolicy::Auto if n <= SIGNALS_AUTO_LIMIT => (true, String::new()),
        SignalsPolicy::Auto => (
            false,
            format!(
                "not read: {n} episodes is more than the automatic limit of {SIGNALS_AUTO_LIMIT}; pass --signals to read every signal table"
            ),
        ),
    };
    let reader = if with_signals {
        let mut columns = COLUMNS.to_vec();
        columns.push("signals_uri");
        ProjectedReader::open(bytes, EPISODES_TABLE, &file, &columns)?
    } else {
        probe
    };
    let t0 = std::time::Instant::now();
    let batches = decode_all(&reader, |b| Batch::decode(b, &file, with_signals))?;
    let decoded = t0.elapsed();
    let parts: Vec<Cells<'_>> = batches
        .par_iter()
        .map(|b| b.cells(&file))
        .collect::<anyhow::Result<_>>()?;
    let mut all = Cells::default();
    for p in parts {
        cells::merge_cells(&mut all, p);
    }
    let aggregated = t0.elapsed();
    let (total, groups) = cells::groups(all, options.by);
    tracing::info!(
        rows = n,
        decode_s = decoded.as_secs_f64(),
        aggregate_s = (aggregated - decoded).as_secs_f64(),
        groups_s = (t0.elapsed() - aggregated).as_secs_f64(),
        "episode table read"
    );

    let signals = if with_signals {
        let jobs: Vec<SignalJob<'_>> = batches
            .iter()
            .flat_map(|b| {
                (0..b.rows).map(move |row| {
                    let (source, sub, emb) = b.key(row);
                    SignalJob {
                        uri: b.signals_uri.as_ref().map_or("", |s| s.value(row)),
                        cell: (source, sub, emb),
                    }
                })
            })
            .collect();
        signals::collect(dir, &jobs, options, progress)?
    } else {
        SignalSection::empty(SignalStatus::Skipped, note)
    };
    Ok(StatsReport {
        format: STATS_FORMAT,
        format_version: STATS_FORMAT_VERSION,
        kind: InputKind::Episodes,
        input: dir.uri().to_string(),
        by: options.by,
        geometry: None,
        total,
        groups,
        rejects: read_rejects(dir)?,
        plan: None,
        shards: None,
        signals,
    })
}

/// The rejects table of the manifest, when it has one (`source` and `reason` decoded).
fn read_rejects(dir: &Location) -> anyhow::Result<Option<Rejects>> {
    if !dir.join(REJECTS_FILE)?.exists()? {
        return Ok(None);
    }
    let reader = super::open_table(dir, REJECTS_FILE, REJECTS_TABLE, &["source", "reason"])?;
    let mut out = Rejects::default();
    for batch in reader.read_all()? {
        let b = ProjectedBatch::new(&batch, reader.file());
        let (source, reason) = (b.utf8("source")?, b.utf8("reason")?);
        for row in 0..b.num_rows() {
            out.episodes += 1;
            *out.by_source
                .entry(source.value(row).to_string())
                .or_default() += 1;
            *out.by_reason
                .entry(reason.value(row).to_string())
                .or_default() += 1;
        }
    }
    Ok(Some(out))
}
