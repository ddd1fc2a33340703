//! The log panel's lines: what the app did and what went wrong, each naming its file.

/// How bad a log line is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Something done.
    Info,
    /// Something to check (units, dropped rows).
    Warn,
    /// Something failed.
    Error,
}

/// One line of the log panel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogEntry {
    /// Severity.
    pub level: Level,
    /// The message (names the file it is about).
    pub text: String,
}

/// The log, oldest first; every line also goes to `tracing`.
#[derive(Debug, Default)]
pub struct Log {
    entries: Vec<LogEntry>,
}

impl Log {
    /// Adds a line and traces it at its level.
    pub fn note(&mut self, level: Level, text: String) {
        match level {
            Level::Error => tracing::error!("{text}"),
            Level::Warn => tracing::warn!("{text}"),
            Level::Info => tracing::info!("{text}"),
        }
        self.entries.push(LogEntry { level, text });
    }

    /// Adds a line without tracing it (a job's captured `tracing` event, already traced).
    pub fn push(&mut self, entry: LogEntry) {
        self.entries.push(entry);
    }

    /// The lines, oldest first.
    #[must_use]
    pub fn entries(&self) -> &[LogEntry] {
        &self.entries
    }

    /// Forgets every line.
    pub fn clear(&mut self) {
        self.entries.clear();
    }
}
