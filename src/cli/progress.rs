//! Progress bars for long work, drawn on standard error only when it is a terminal (indicatif
//! hides them otherwise, so piped and scripted runs stay quiet).

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// One task's bar: a spinner reading "starting" until the number of steps is known, then a
/// bar of `done/total UNIT` (never a full "0/0" before the first step).
pub struct Progress {
    bar: ProgressBar,
    unit: &'static str,
}

impl Progress {
    /// A bar for `prefix` (a file or task name) counting `unit` (e.g. "passes"), standalone
    /// or in `multi` beside others.
    pub fn new(
        multi: Option<&MultiProgress>,
        prefix: impl Into<String>,
        unit: &'static str,
    ) -> Progress {
        let bar = ProgressBar::no_length();
        let bar = match multi {
            Some(m) => m.add(bar),
            None => bar,
        };
        if let Ok(style) = ProgressStyle::with_template("{prefix:>28} {spinner} {msg}") {
            bar.set_style(style);
        }
        bar.set_prefix(prefix.into());
        bar.set_message("starting");
        Progress { bar, unit }
    }

    /// `done` of `total` steps, with a note on the last one.
    pub fn set(&self, done: usize, total: usize, message: impl Into<String>) {
        if self.bar.length() != Some(total as u64) {
            let template = format!(
                "{{prefix:>28}} [{{bar:30}}] {{pos}}/{{len}} {} {{msg}}",
                self.unit
            );
            if let Ok(style) = ProgressStyle::with_template(&template) {
                self.bar.set_style(style.progress_chars("=> "));
            }
            self.bar.set_length(total as u64);
        }
        self.bar.set_position(done as u64);
        self.bar.set_message(message.into());
    }

    /// Prints a line above the bar (or plainly, when there is no bar).
    pub fn println(&self, line: impl AsRef<str>) {
        if self.bar.is_hidden() {
            eprintln!("{}", line.as_ref());
        } else {
            self.bar.println(line);
        }
    }

    /// Removes the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
