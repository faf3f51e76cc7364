//! SIGINT, SIGTERM and SIGHUP (SPEC section 1: exit status 130, 143; 129 for SIGHUP).
//!
//! A thread of its own receives the signals (signal-hook's iterator: no work in a signal
//! handler), so reacting to one may take locks and delete files. While work is in flight that
//! must not be cut (frames rendering or being written: [`graceful`]), the first signal only sets a
//! flag; the frame loops look at it ([`check`]) between frames, finish or discard the frame in
//! hand, drain the GPU, tear the device down and print how to resume. Any other time (a scene
//! loading, a device opening), and at a second signal, lampa stops at once: it deletes the
//! temporary files it is writing, prints one line and exits with `_exit`, leaving only whole files.
//!
//! A signal that was ignored when lampa started (SIGHUP under `nohup`, SIGINT in a background
//! job of a script) stays ignored.

use lampa::Error;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU64, Ordering};
use std::sync::{Mutex, PoisonError};

/// The first signal received, 0 for none.
static RECEIVED: AtomicI32 = AtomicI32::new(0);
/// Whether the first signal waits for the frame loop to stop.
static GRACEFUL: AtomicBool = AtomicBool::new(false);
/// Frames written so far, for the message of a stop at once.
static WRITTEN: AtomicU64 = AtomicU64::new(0);
/// Whether the message of a stop at once counts the frames written.
static COUNTS_FRAMES: AtomicBool = AtomicBool::new(false);
/// What that message ends with: how to resume, or what was not written.
static STOP_NOTE: Mutex<String> = Mutex::new(String::new());

#[cfg(unix)]
use libc::{SIGHUP, SIGINT, SIGTERM};
#[cfg(not(unix))]
const SIGHUP: i32 = 1;
#[cfg(not(unix))]
const SIGINT: i32 = 2;
#[cfg(not(unix))]
const SIGTERM: i32 = 15;

/// The signal's name, as messages and shells spell it.
pub fn name(signal: i32) -> &'static str {
    match signal {
        SIGINT => "SIGINT",
        SIGTERM => "SIGTERM",
        SIGHUP => "SIGHUP",
        _ => "a signal",
    }
}

/// Starts receiving the signals. Call once, first thing: until [`graceful`] is turned on, a
/// signal stops lampa at once.
pub fn install() {
    #[cfg(unix)]
    {
        let wanted: Vec<i32> = [SIGINT, SIGTERM, SIGHUP]
            .into_iter()
            .filter(|&s| !ignored_at_start(s))
            .collect();
        let mut signals = match signal_hook::iterator::Signals::new(&wanted) {
            Ok(signals) => signals,
            Err(e) => {
                log::warn!("cannot take over SIGINT, SIGTERM and SIGHUP ({e}); they end lampa at once, without cleaning up");
                return;
            }
        };
        let spawned = std::thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                for signal in signals.forever() {
                    on_signal(signal);
                }
            });
        if let Err(e) = spawned {
            log::warn!("cannot start the signal thread ({e})");
        }
    }
}

/// Whether `signal` is ignored now, as lampa was started (`nohup` ignores SIGHUP; a shell ignores
/// SIGINT in a background job of a script). Taking such a signal over would undo what the user
/// asked for.
#[cfg(unix)]
fn ignored_at_start(signal: i32) -> bool {
    // SAFETY: a zeroed sigaction is a valid out-parameter, and a null new action makes
    // sigaction only read the current disposition.
    unsafe {
        let mut current: libc::sigaction = std::mem::zeroed();
        libc::sigaction(signal, std::ptr::null(), &mut current) == 0
            && current.sa_sigaction == libc::SIG_IGN
    }
}

/// Turns the waiting for the frame loop on (while frames are in flight) or off.
pub fn graceful(on: bool) {
    GRACEFUL.store(on, Ordering::SeqCst);
}

/// Counts a frame written, for the message of a stop at once.
pub fn note_written() {
    WRITTEN.fetch_add(1, Ordering::SeqCst);
}

/// What the line of a stop at once says: the count of frames written (with `counts_frames`),
/// then `note` (`; to resume, ...`, or what was not written).
pub fn set_stop_note(counts_frames: bool, note: String) {
    COUNTS_FRAMES.store(counts_frames, Ordering::SeqCst);
    *STOP_NOTE.lock().unwrap_or_else(PoisonError::into_inner) = note;
}

/// The first signal received, if any.
pub fn received() -> Option<i32> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// `Err(Error::Interrupted)` once a signal has come: frame sinks return it to stop their loop.
pub fn check() -> Result<(), Error> {
    match received() {
        None => Ok(()),
        Some(signal) => Err(Error::Interrupted {
            signal,
            name: name(signal),
        }),
    }
}

fn on_signal(signal: i32) {
    let first = RECEIVED
        .compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst)
        .is_ok();
    if first && GRACEFUL.load(Ordering::SeqCst) {
        log::info!(
            "{}: stopping after the frame in flight (a second signal stops at once)",
            name(signal)
        );
        if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            raw_stderr(&format!(
                "\nlampa: {}: finishing the frame in flight; press Ctrl-C again to stop at once\n",
                name(signal)
            ));
        }
        return;
    }
    stop_at_once(signal, first);
}

/// Deletes the temporary files being written, says so in one line and exits: nothing unwinds,
/// nothing is torn down (the OS reclaims the device), and no file is left half-written.
fn stop_at_once(signal: i32, first: bool) -> ! {
    lampa::capture::remove_temporaries_before_exit();
    let written = WRITTEN.load(Ordering::SeqCst);
    let counted = if COUNTS_FRAMES.load(Ordering::SeqCst) {
        let frames = if written == 1 { "frame" } else { "frames" };
        format!("; {written} {frames} written, each whole")
    } else {
        String::new()
    };
    // try_lock: the lock is only ever held for a moment, but a stop at once must never wait.
    let note = STOP_NOTE.try_lock().map(|n| n.clone()).unwrap_or_default();
    let again = if first { "" } else { " again" };
    raw_stderr(&format!(
        "lampa: {}{again}: stopped at once{counted}{note}\n",
        name(signal)
    ));
    exit_now(128 + signal)
}

/// Writes to file descriptor 2 without taking the lock of `std::io::stderr`, which the main
/// thread may hold while blocked on a full pipe: a stop at once must not wait for it.
fn raw_stderr(text: &str) {
    #[cfg(unix)]
    // SAFETY: writes at most `text.len()` bytes from a live buffer to fd 2; a failure (closed
    // or full stderr) is ignored, as all stderr output is.
    unsafe {
        libc::write(2, text.as_ptr().cast(), text.len());
    }
    #[cfg(not(unix))]
    crate::cli::output::eprint(text);
}

fn exit_now(status: i32) -> ! {
    #[cfg(unix)]
    {
        // `_exit`: no atexit handlers or destructors, which could run into the device the main
        // thread is still using.
        signal_hook::low_level::exit(status)
    }
    #[cfg(not(unix))]
    std::process::exit(status)
}
