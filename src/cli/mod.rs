//! The parts of the `lampa` binary that are not argument parsing: printing that never panics,
//! error text, the environment's checks, interrupts, and frame sequences with resume. They are
//! the binary's own (main.rs declares them); the library knows nothing of processes or signals.

pub mod frames;
pub mod heap;
pub mod interrupt;
pub mod output;
pub mod sequence;

use lampa::gpu::commands::{DEFAULT_FENCE_TIMEOUT, FENCE_TIMEOUT_VAR};
use lampa::gpu::context::LOADER_VAR;
use lampa::Error;

/// An error as one paragraph: the message and each cause after it, except causes whose text the
/// message already holds (lampa's messages quote the OS error they wrap, so printing the chain
/// as it is would say "Permission denied" twice).
pub fn error_text(error: &anyhow::Error) -> String {
    let mut text = error.to_string();
    for cause in error.chain().skip(1) {
        let cause = cause.to_string();
        if !text.contains(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
    }
    text
}

/// Refuses environment variables lampa reads but could not use, before anything is opened:
/// ignoring them would silently run with a default the user tried to change.
pub fn check_environment() -> Result<(), Error> {
    if let Some(value) = std::env::var_os(FENCE_TIMEOUT_VAR) {
        let text = value.to_string_lossy();
        if text.trim().parse::<u64>().is_err() {
            return Err(Error::Usage(format!(
                "{FENCE_TIMEOUT_VAR}={}: expected a whole number of milliseconds, 0 or more \
                 (the default is {}); unset it to use the default",
                output::quoted(&text),
                DEFAULT_FENCE_TIMEOUT.as_millis()
            )));
        }
    }
    if std::env::var_os(LOADER_VAR).is_some_and(|v| v.is_empty()) {
        return Err(Error::Usage(format!(
            "{LOADER_VAR} is set but empty: name the Vulkan loader library to open (such as \
             /usr/lib/x86_64-linux-gnu/libvulkan.so.1), or unset it to use the system's \
             libvulkan.so.1"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_already_quoted_is_not_repeated() {
        let os = std::io::Error::from_raw_os_error(13);
        let quoted = anyhow::Error::new(lampa::capture::CaptureError::NotWritable {
            path: "a.png".into(),
            source: os,
        });
        let text = error_text(&quoted);
        assert_eq!(text.matches("Permission denied").count(), 1, "{text}");
        let wrapped = anyhow::anyhow!("inner cause").context("outer message");
        assert_eq!(error_text(&wrapped), "outer message: inner cause");
    }
}
