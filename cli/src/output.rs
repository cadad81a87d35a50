//! Writing results to stdout. A closed pipe (`wamdata ... | head`) is not an error: the error
//! propagates as `io::ErrorKind::BrokenPipe` and `main` exits 0.

use std::io::{self, Write};

use serde::Serialize;
use wamdata_curate::job::report::{self, TableStyle};

/// Writes `text` to stdout, flushing.
pub(crate) fn print(text: &str) -> io::Result<()> {
    let mut out = io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()
}

/// Writes `value` as pretty JSON (plus a newline) to stdout.
pub(crate) fn print_json<T: Serialize>(value: &T) -> anyhow::Result<()> {
    let mut text = serde_json::to_string_pretty(value)?;
    text.push('\n');
    print(&text)?;
    Ok(())
}

/// Whether an error is (caused by) a closed stdout pipe.
pub(crate) fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|e| {
        e.downcast_ref::<io::Error>()
            .is_some_and(|io| io.kind() == io::ErrorKind::BrokenPipe)
    })
}

/// Formats rows as an aligned text table; columns listed in `right` are right-aligned (numbers).
/// Every row has one cell per header. The workspace's one table formatter, in its text style.
pub(crate) fn table(headers: &[&str], rows: &[Vec<String>], right: &[usize]) -> String {
    report::table(TableStyle::Text, headers, rows, right)
}

/// `1234567` → `1,234,567` (the curation report's formatter: one copy in the workspace).
pub(crate) use report::thousands;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thousands_separators() {
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(1_000), "1,000");
        assert_eq!(thousands(518_500_000), "518,500,000");
    }
}
