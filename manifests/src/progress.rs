//! Progress reporting from stages to whoever draws it: the one progress trait of the workspace.
//! Every stage (ingest, its remote staging, curate's measure and clean phases, the shard writer,
//! the trainer, stats and card) calls a [`Progress`]; only the CLI implements one that draws
//! (indicatif, on stderr, off when not a terminal or with `--quiet`).

/// A phase of a stage: `total` units of `unit`, of which `done` are done when it starts (a
/// resumed run).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Phase<'a> {
    /// What the phase is (`ingest`, `measure`, `clean`, `frames`, `train`).
    pub name: &'a str,
    /// What one unit is (`episodes`, `frames`, `steps`, `objects`).
    pub unit: &'a str,
    /// Units of the phase.
    pub total: u64,
    /// Units already done when the phase starts (0 but for a resumed training run).
    pub done: u64,
}

impl<'a> Phase<'a> {
    /// A phase of `total` units, none done yet.
    pub fn new(name: &'a str, unit: &'a str, total: u64) -> Phase<'a> {
        Phase {
            name,
            unit,
            total,
            done: 0,
        }
    }
}

/// A sink for progress updates. Implementations must be cheap and thread-safe: stages call it
/// from rayon workers.
pub trait Progress: Send + Sync {
    /// A phase starts (the previous one, if any, is over).
    fn start(&self, phase: Phase<'_>);
    /// `n` more units done.
    fn advance(&self, n: u64);
    /// `n` more frames processed within the current units (curate's measure and clean phases
    /// count episodes and report the frames they hold, for a frames-per-second rate).
    fn frames(&self, _n: u64) {}
    /// A short status beside the bar (training: the latest loss).
    fn status(&self, _text: &str) {}
    /// Something the user should know that does not stop the stage (a `latest.json` naming a
    /// checkpoint that is gone, so an older one is resumed). The default logs it.
    fn warn(&self, message: &str) {
        tracing::warn!("{message}");
    }
    /// The phase is over.
    fn finish(&self);
}

/// A sink that discards everything (tests, `--quiet`, library use); warnings are still logged.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn start(&self, _phase: Phase<'_>) {}
    fn advance(&self, _n: u64) {}
    fn finish(&self) {}
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;

    use super::*;

    #[derive(Default)]
    struct Log(Mutex<Vec<String>>);

    impl Progress for Log {
        fn start(&self, p: Phase<'_>) {
            self.0.lock().unwrap().push(format!(
                "start {} {}/{} {}",
                p.name, p.done, p.total, p.unit
            ));
        }
        fn advance(&self, n: u64) {
            self.0.lock().unwrap().push(format!("advance {n}"));
        }
        fn frames(&self, n: u64) {
            self.0.lock().unwrap().push(format!("frames {n}"));
        }
        fn finish(&self) {
            self.0.lock().unwrap().push("finish".into());
        }
    }

    #[test]
    fn a_phase_reports_through_the_trait_object() {
        let log = Log::default();
        let p: &dyn Progress = &log;
        p.start(Phase::new("measure", "episodes", 2));
        p.advance(1);
        p.frames(33);
        p.status("ignored by this sink");
        p.finish();
        assert_eq!(
            *log.0.lock().unwrap(),
            [
                "start measure 0/2 episodes",
                "advance 1",
                "frames 33",
                "finish"
            ]
        );
    }
}
