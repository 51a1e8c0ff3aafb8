//! The daemon's tracing output, on stderr:
//! - under systemd (`JOURNAL_STREAM` set, which systemd does for a unit whose stderr goes to
//!   the journal): plain lines, no timestamp (the journal adds its own), no colour;
//! - on a terminal: the human format with timestamps and colour;
//! - anything else (a pipe, a file): timestamps, no colour.
//!
//! `JOURNAL_STREAM` is systemd's documented variable, not ours; the level comes from the
//! config (`logs.level`), never from the environment.

use std::io::IsTerminal;

use tracing_subscriber::filter::LevelFilter;

/// Where the output goes, as detected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogStyle {
    Journal,
    Terminal,
    Plain,
}

/// Detects the style (see the module doc).
pub fn detect() -> LogStyle {
    if std::env::var_os("JOURNAL_STREAM").is_some() {
        LogStyle::Journal
    } else if std::io::stderr().is_terminal() {
        LogStyle::Terminal
    } else {
        LogStyle::Plain
    }
}

/// Installs the global subscriber at `level` (`error` .. `trace`, validated by the config).
/// A second call does nothing (tests start several daemons in one process).
pub fn init(level: &str) {
    let level: LevelFilter = level.parse().unwrap_or(LevelFilter::INFO);
    let builder = tracing_subscriber::fmt().with_max_level(level).with_writer(std::io::stderr).with_target(false);
    let _ = match detect() {
        LogStyle::Journal => builder.without_time().with_ansi(false).try_init(),
        LogStyle::Terminal => builder.with_ansi(true).try_init(),
        LogStyle::Plain => builder.with_ansi(false).try_init(),
    };
}
