//! rosbag2 sqlite3 storage (`.db3`) through `rusqlite` (SQLite built from source): tables
//! `topics(id, name, type, serialization_format, ...)` and `messages(id, topic_id, timestamp,
//! data)`. Files are opened read-only and immutable (no locks, no journal: a bag on read-only
//! media opens). Messages stream by pages of rows in `id` order (keyset pagination), a page
//! holding at most [`PAGE_ROWS`] rows and about [`PAGE_BYTES`] bytes.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rusqlite::{Connection, OpenFlags};

use super::{
    BagError, BagErrorKind, BagMessage, Encoding, Location, MessageFilter, MsgType, Topic,
};

/// The first bytes of an SQLite database file.
pub(crate) const MAGIC: &[u8] = b"SQLite format 3\0";
/// Rows fetched per page.
pub(crate) const PAGE_ROWS: usize = 64;
/// A page stops growing past this many bytes of message data.
pub(crate) const PAGE_BYTES: usize = 32 << 20;

fn sql_err(path: &Path, at: Location, e: rusqlite::Error) -> BagError {
    BagError {
        path: Some(path.to_path_buf()),
        at,
        kind: BagErrorKind::Sqlite(e.to_string()),
    }
}

/// A `file:` URI for a path, percent-encoding what a URI may not hold.
fn uri(path: &Path) -> String {
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut out = String::from("file:");
    for b in abs.to_string_lossy().bytes() {
        if b.is_ascii_alphanumeric() || b"/-_.~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out.push_str("?immutable=1");
    out
}

fn open(path: &Path) -> Result<Connection, BagError> {
    Connection::open_with_flags(
        uri(path),
        OpenFlags::SQLITE_OPEN_READ_ONLY
            | OpenFlags::SQLITE_OPEN_URI
            | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(|e| sql_err(path, Location::File, e))
}

/// One row of `topics`.
struct TopicRow {
    id: i64,
    name: String,
    msg_type: String,
    format: String,
}

fn topic_rows(path: &Path, conn: &Connection) -> Result<Vec<TopicRow>, BagError> {
    let err = |e| sql_err(path, Location::File, e);
    let mut st = conn
        .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
        .map_err(err)?;
    let rows = st
        .query_map([], |r| {
            Ok(TopicRow {
                id: r.get(0)?,
                name: r.get(1)?,
                msg_type: r.get(2)?,
                format: r.get(3)?,
            })
        })
        .map_err(err)?;
    rows.collect::<Result<Vec<_>, _>>().map_err(err)
}

/// The topics of sqlite3 storage files (merged by name, counts summed).
pub(crate) fn topics(files: &[PathBuf]) -> Result<Vec<Topic>, BagError> {
    let mut by_name: BTreeMap<String, Topic> = BTreeMap::new();
    for path in files {
        let conn = open(path)?;
        let err = |e| sql_err(path, Location::File, e);
        let mut counts: HashMap<i64, u64> = HashMap::new();
        {
            let mut st = conn
                .prepare("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id")
                .map_err(err)?;
            let rows = st
                .query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?)))
                .map_err(err)?;
            for row in rows {
                let (id, n) = row.map_err(err)?;
                counts.insert(id, u64::try_from(n).unwrap_or(0));
            }
        }
        for t in topic_rows(path, &conn)? {
            let encoding = Encoding::parse(&t.format).ok_or_else(|| {
                BagError::file(
                    path,
                    BagErrorKind::Sqlite(format!(
                        "topic {} has serialization_format '{}' (only cdr and ros1 are read)",
                        t.name, t.format
                    )),
                )
            })?;
            let n = counts.get(&t.id).copied().unwrap_or(0);
            by_name
                .entry(t.name.clone())
                .and_modify(|x| x.message_count += n)
                .or_insert(Topic {
                    name: t.name,
                    msg_type: MsgType::new(t.msg_type),
                    encoding,
                    message_count: n,
                    md5sum: None,
                    definition: None,
                });
        }
    }
    Ok(by_name.into_values().collect())
}

/// The messages of one or more sqlite3 storage files, in row order.
pub(crate) struct SqliteMessages {
    files: Vec<PathBuf>,
    file_idx: usize,
    /// The open file, its `topic_id` → topic index map and the SQL of a page.
    current: Option<(Connection, HashMap<i64, usize>, String)>,
    last_id: i64,
    page: VecDeque<BagMessage>,
    filter: MessageFilter,
    topics: Vec<Topic>,
    names: Vec<Arc<str>>,
}

impl SqliteMessages {
    pub(crate) fn new(
        files: &[PathBuf],
        filter: &MessageFilter,
        topics: &[Topic],
        names: &[Arc<str>],
    ) -> Self {
        SqliteMessages {
            files: files.to_vec(),
            file_idx: 0,
            current: None,
            last_id: i64::MIN,
            page: VecDeque::new(),
            filter: filter.clone(),
            topics: topics.to_vec(),
            names: names.to_vec(),
        }
    }

    fn open_next(&mut self) -> Result<bool, BagError> {
        let Some(path) = self.files.get(self.file_idx) else {
            return Ok(false);
        };
        let conn = open(path)?;
        let mut ids = HashMap::new();
        for t in topic_rows(path, &conn)? {
            if let Some(i) = self.topics.iter().position(|x| x.name == t.name)
                && self.filter.wants_topic(&t.name)
            {
                ids.insert(t.id, i);
            }
        }
        let mut sql =
            String::from("SELECT id, topic_id, timestamp, data FROM messages WHERE id > ?1");
        if self.filter.topic_names().is_some() {
            let list: Vec<String> = ids.keys().map(|k| k.to_string()).collect();
            sql.push_str(&format!(" AND topic_id IN ({})", list.join(",")));
        }
        if let Some(s) = self.filter.start_ns() {
            sql.push_str(&format!(
                " AND timestamp >= {}",
                i64::try_from(s).unwrap_or(i64::MAX)
            ));
        }
        if let Some(e) = self.filter.end_ns() {
            sql.push_str(&format!(
                " AND timestamp < {}",
                i64::try_from(e).unwrap_or(i64::MAX)
            ));
        }
        sql.push_str(&format!(" ORDER BY id LIMIT {PAGE_ROWS}"));
        self.current = Some((conn, ids, sql));
        self.last_id = i64::MIN;
        Ok(true)
    }

    /// Fetches the next page of the current file; `false` when the file has no more rows.
    fn fetch(&mut self) -> Result<bool, BagError> {
        let path = &self.files[self.file_idx];
        let (conn, ids, sql) = self.current.as_ref().expect("a file is open");
        let at = Location::Row(self.last_id);
        let mut st = conn
            .prepare_cached(sql)
            .map_err(|e| sql_err(path, at.clone(), e))?;
        let mut rows = st
            .query([self.last_id])
            .map_err(|e| sql_err(path, at.clone(), e))?;
        let mut n = 0usize;
        let mut bytes = 0usize;
        while let Some(row) = rows
            .next()
            .map_err(|e| sql_err(path, Location::Row(self.last_id), e))?
        {
            let id: i64 = row
                .get(0)
                .map_err(|e| sql_err(path, Location::Row(self.last_id), e))?;
            let at = || Location::Row(id);
            if id <= self.last_id {
                // `ORDER BY id` over a corrupt b-tree: the next page would start again before
                // this row and the stream would never end (found by tests/bag_fuzz.rs)
                return Err(BagError {
                    path: Some(path.clone()),
                    at: at(),
                    kind: BagErrorKind::Sqlite(format!(
                        "message row {id} comes after row {} in id order: the database is corrupt",
                        self.last_id
                    )),
                });
            }
            let topic_id: i64 = row.get(1).map_err(|e| sql_err(path, at(), e))?;
            let ts: i64 = row.get(2).map_err(|e| sql_err(path, at(), e))?;
            let data: Vec<u8> = row.get(3).map_err(|e| sql_err(path, at(), e))?;
            self.last_id = id;
            n += 1;
            bytes += data.len();
            if let Some(&topic_idx) = ids.get(&topic_id) {
                let log_time_ns = u64::try_from(ts).map_err(|_| BagError {
                    path: Some(path.clone()),
                    at: at(),
                    kind: BagErrorKind::Sqlite(format!("negative timestamp {ts}")),
                })?;
                if self.filter.contains_time(log_time_ns) {
                    self.page.push_back(BagMessage {
                        topic_idx,
                        topic: self.names[topic_idx].clone(),
                        log_time_ns,
                        data,
                    });
                }
            } else if self.filter.topic_names().is_none() {
                return Err(BagError {
                    path: Some(path.clone()),
                    at: at(),
                    kind: BagErrorKind::Sqlite(format!(
                        "message of topic_id {topic_id}, which the topics table does not declare"
                    )),
                });
            }
            if bytes >= PAGE_BYTES {
                break;
            }
        }
        Ok(n > 0)
    }

    pub(crate) fn next_message(&mut self) -> Result<Option<BagMessage>, BagError> {
        loop {
            if let Some(m) = self.page.pop_front() {
                return Ok(Some(m));
            }
            if self.current.is_none() && !self.open_next()? {
                return Ok(None);
            }
            if !self.fetch()? {
                self.current = None;
                self.file_idx += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uris_escape_what_sqlite_would_read_as_query() {
        let u = uri(Path::new("/a b/c?d#e%f.db3"));
        assert_eq!(u, "file:/a%20b/c%3Fd%23e%25f.db3?immutable=1");
    }
}
