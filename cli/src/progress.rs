//! The one drawing implementation of [`wamdata_manifests::progress::Progress`]: an indicatif bar
//! on stderr, hidden with `--quiet` or when stderr is not a terminal. Every stage reports
//! through it: phases of episodes (with a frames-per-second rate where the stage counts frames),
//! frames, objects or training steps (with the latest loss as the status).

use std::io::IsTerminal;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle};
use wamdata_manifests::progress::{Phase, Progress};

/// A progress bar on stderr.
pub(crate) struct Bar {
    bar: ProgressBar,
    /// Frames reported in the current phase (for the frames-per-second rate).
    frames: Arc<AtomicU64>,
}

impl Bar {
    /// A bar that draws only when allowed and useful.
    pub(crate) fn new(quiet: bool) -> Bar {
        let bar = ProgressBar::hidden();
        if !quiet && std::io::stderr().is_terminal() {
            bar.set_draw_target(ProgressDrawTarget::stderr());
        }
        Bar {
            bar,
            frames: Arc::new(AtomicU64::new(0)),
        }
    }

    fn style(&self, unit: &str) -> ProgressStyle {
        let f = self.frames.clone();
        let template = format!(
            "{{msg:>12}} [{{bar:30}}] {{human_pos}}/{{human_len}} {unit} {{rate}} eta {{eta}}"
        );
        let style = ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        // episodes that report their frames show frames per second, anything else units per second
        style.with_key(
            "rate",
            move |state: &ProgressState, w: &mut dyn std::fmt::Write| {
                let secs = state.elapsed().as_secs_f64().max(1e-3);
                let frames = f.load(Ordering::Relaxed);
                let _ = if frames > 0 {
                    write!(w, "{:.0} frames/s", frames as f64 / secs)
                } else {
                    write!(w, "{:.1}/s", state.per_sec())
                };
            },
        )
    }
}

impl Progress for Bar {
    fn start(&self, phase: Phase<'_>) {
        self.frames.store(0, Ordering::Relaxed);
        self.bar.reset();
        self.bar.set_style(self.style(phase.unit));
        self.bar.set_length(phase.total);
        self.bar.set_position(phase.done);
        self.bar.set_message(phase.name.to_string());
    }
    fn advance(&self, n: u64) {
        self.bar.inc(n);
    }
    fn frames(&self, n: u64) {
        self.frames.fetch_add(n, Ordering::Relaxed);
    }
    fn status(&self, text: &str) {
        self.bar.set_message(text.to_string());
    }
    fn warn(&self, message: &str) {
        self.bar.suspend(|| tracing::warn!("{message}"));
    }
    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
