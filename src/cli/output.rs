//! Standard output and standard error that never panic (`println!` panics when a write fails).
//!
//! - A closed pipe on stdout (`lampa check room.toml | head -3`) ends the output quietly: the
//!   reader has all it wanted, so the command goes on to finish its work and exits 0, printing
//!   nothing more, as ripgrep and the GNU tools behave in a pipeline.
//! - Any other stdout failure (`> /dev/full`, a disk full under a redirect) is a runtime error:
//!   one line on stderr, exit status 1.
//! - A stderr that cannot be written (`2>/dev/full`) is ignored: there is nowhere to report it,
//!   and it must not change the exit status the command would have had.

use std::io::{self, Write};
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once stdout is found to be a closed pipe; later output is dropped.
static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);

/// Standard output could not be written for a reason other than a closed pipe.
#[derive(Debug, thiserror::Error)]
#[error("cannot write to standard output: {0}")]
pub struct StdoutError(io::Error);

/// Writes `text` to stdout and flushes it.
pub fn print(text: &str) -> Result<(), StdoutError> {
    if STDOUT_CLOSED.load(Ordering::Relaxed) {
        return Ok(());
    }
    let mut out = io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == io::ErrorKind::BrokenPipe => {
            STDOUT_CLOSED.store(true, Ordering::Relaxed);
            Ok(())
        }
        Err(e) => Err(StdoutError(e)),
    }
}

/// Writes `text` to stderr, ignoring failure (see the module's notes).
pub fn eprint(text: &str) {
    let _ = io::stderr().lock().write_all(text.as_bytes());
}

/// `println!` that returns a [`StdoutError`] instead of panicking.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::cli::output::print(&format!("{}\n", format_args!($($arg)*)))
    };
}

/// `eprintln!` that cannot panic.
macro_rules! errln {
    ($($arg:tt)*) => {
        $crate::cli::output::eprint(&format!("{}\n", format_args!($($arg)*)))
    };
}

pub(crate) use {errln, outln};

/// `text` quoted for a message: escaped as Rust escapes strings (control and bidirectional
/// characters made visible) and cut to 64 characters, so a hostile value cannot flood or
/// rearrange the message around it.
pub fn quoted(text: &str) -> String {
    const MAX: usize = 64;
    let cut: String = text.chars().take(MAX).collect();
    let more = if text.chars().count() > MAX {
        "..."
    } else {
        ""
    };
    format!("{:?}{more}", cut)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting_escapes_and_cuts() {
        assert_eq!(quoted("abc"), "\"abc\"");
        assert_eq!(quoted("a\u{202e}b"), "\"a\\u{202e}b\"");
        let long = quoted(&"x".repeat(1000));
        assert!(long.len() < 80 && long.ends_with("..."), "{long}");
    }
}
