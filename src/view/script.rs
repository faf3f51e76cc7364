//! Scripted input (`lampa view --script FILE`), so a session runs unattended: one event a line,
//!
//! ```text
//! # frame numbers count the window's redraws from 0; `1.5s` is seconds of the session instead
//! 2     resize 320 240
//! 4     key M
//! 6     drag left 40 0
//! 7     wheel 2
//! 8     screenshot out.png
//! 9     quit
//! ```
//!
//! Frames make a session deterministic (every frame advances the animation by one frame of the
//! scene's `fps` under a script); seconds follow the wall clock. Events run in file order once
//! their time has come.

use crate::Error;
use std::path::{Path, PathBuf};

/// When an event is due.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum When {
    /// At the window's n-th redraw, counted from 0.
    Frame(u64),
    /// This many seconds after the session started.
    Seconds(f64),
}

/// A mouse button that drags the camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Button {
    /// Orbits about the target.
    Left,
    /// Pans.
    Right,
    /// Pans, as the right button.
    Middle,
}

/// What a scripted line does.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// Asks the window for this inner size in pixels (0 x 0 minimises it).
    Resize(u32, u32),
    /// Presses a key, by the name [`super::controls::key_action`] takes.
    Key(String),
    /// Drags with a button by so many pixels.
    Drag(Button, f64, f64),
    /// Turns the wheel by so many lines (positive zooms in).
    Wheel(f64),
    /// Writes the frame on screen to this file, as F12 does.
    Screenshot(PathBuf),
    /// Ends the session.
    Quit,
}

/// One line of a script.
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    /// When it is due.
    pub when: When,
    /// What it does.
    pub command: Command,
}

/// Reads and parses the script at `path`; an error names the file, the line and the word at fault.
pub fn load(path: &Path) -> Result<Vec<Event>, Error> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::Usage(format!("{}: cannot read the script: {e}", path.display())))?;
    parse(&text, path)
}

/// Parses a script's text; `path` only names it in errors.
pub fn parse(text: &str, path: &Path) -> Result<Vec<Event>, Error> {
    let mut events = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let content = line.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let fail = |what: String| {
            Error::Usage(format!(
                "{}:{line_no}: {what}; a line is `FRAME COMMAND [ARGS]` (or `SECONDSs COMMAND`), \
                 with COMMAND one of resize W H, key NAME, drag left|right|middle DX DY, \
                 wheel LINES, screenshot FILE, quit",
                path.display()
            ))
        };
        let words: Vec<&str> = content.split_whitespace().collect();
        let when = match words[0].strip_suffix('s') {
            Some(secs) => match secs.parse::<f64>() {
                Ok(s) if s.is_finite() && s >= 0.0 => When::Seconds(s),
                _ => return Err(fail(format!("`{}` is not a time in seconds", words[0]))),
            },
            None => match words[0].parse::<u64>() {
                Ok(f) => When::Frame(f),
                Err(_) => return Err(fail(format!("`{}` is not a frame number", words[0]))),
            },
        };
        let Some(&name) = words.get(1) else {
            return Err(fail("a time with no command".into()));
        };
        let args = &words[2..];
        let number = |s: &str| -> Result<f64, Error> {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| fail(format!("`{s}` is not a number")))
        };
        let arity = |n: usize| {
            if args.len() == n {
                Ok(())
            } else {
                Err(fail(format!(
                    "`{name}` takes {n} argument(s), {} given",
                    args.len()
                )))
            }
        };
        let command = match name {
            "resize" => {
                arity(2)?;
                let size = |s: &str| {
                    s.parse::<u32>()
                        .ok()
                        .filter(|&v| v <= 16384)
                        .ok_or_else(|| fail(format!("`{s}` is not a size from 0 to 16384")))
                };
                Command::Resize(size(args[0])?, size(args[1])?)
            }
            "key" => {
                arity(1)?;
                if super::controls::key_action(args[0]).is_none() {
                    return Err(fail(format!(
                        "`{}` is not a key lampa view uses ({})",
                        args[0],
                        super::controls::KEY_NAMES
                    )));
                }
                Command::Key(args[0].to_string())
            }
            "drag" => {
                arity(3)?;
                let button = match args[0] {
                    "left" => Button::Left,
                    "right" => Button::Right,
                    "middle" => Button::Middle,
                    other => return Err(fail(format!("`{other}` is not left, right or middle"))),
                };
                Command::Drag(button, number(args[1])?, number(args[2])?)
            }
            "wheel" => {
                arity(1)?;
                Command::Wheel(number(args[0])?)
            }
            "screenshot" => {
                arity(1)?;
                Command::Screenshot(PathBuf::from(args[0]))
            }
            "quit" => {
                arity(0)?;
                Command::Quit
            }
            other => return Err(fail(format!("`{other}` is not a command"))),
        };
        events.push(Event { when, command });
    }
    Ok(events)
}

/// The events of a script, handed out as their time comes.
pub struct Player {
    events: std::collections::VecDeque<Event>,
}

impl Player {
    /// Plays `events` in order.
    pub fn new(events: Vec<Event>) -> Player {
        Player {
            events: events.into(),
        }
    }

    /// The next event due at redraw `frame`, `seconds` into the session; events are taken in
    /// file order, so a later line never runs before an earlier one.
    pub fn next_due(&mut self, frame: u64, seconds: f64) -> Option<Command> {
        let due = match self.events.front()?.when {
            When::Frame(f) => frame >= f,
            When::Seconds(s) => seconds >= s,
        };
        due.then(|| self.events.pop_front().map(|e| e.command))
            .flatten()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_script_parses_frames_seconds_and_every_command() {
        let text = "# a session\n2 resize 320 240\n4 key M\n5 drag left 40 -3.5\n\
                    6 wheel 2 # zoom in\n1.5s screenshot out.png\n9 quit\n";
        let events = parse(text, Path::new("s.txt")).unwrap();
        assert_eq!(events.len(), 6);
        assert_eq!(events[0].when, When::Frame(2));
        assert_eq!(events[0].command, Command::Resize(320, 240));
        assert_eq!(events[1].command, Command::Key("M".into()));
        assert_eq!(events[2].command, Command::Drag(Button::Left, 40.0, -3.5));
        assert_eq!(events[4].when, When::Seconds(1.5));
        assert_eq!(events[5].command, Command::Quit);
    }

    #[test]
    fn a_bad_line_names_the_file_line_and_word() {
        for (text, word) in [
            ("1 key Z\n", "`Z`"),
            ("x quit\n", "`x`"),
            ("\n3 resize 10\n", "takes 2"),
            ("1 jump\n", "`jump`"),
        ] {
            let e = parse(text, Path::new("s.txt")).unwrap_err().to_string();
            assert!(e.starts_with("s.txt:"), "{e}");
            assert!(e.contains(word), "{e}");
            assert_eq!(Error::Usage(e).exit_code(), 2);
        }
        let e = parse("\n3 resize 10\n", Path::new("s.txt")).unwrap_err();
        assert!(e.to_string().starts_with("s.txt:2:"), "{e}");
    }

    #[test]
    fn events_come_in_order_when_due() {
        let events = parse("2 key M\n1 key V\n0.5s quit\n", Path::new("s")).unwrap();
        let mut player = Player::new(events);
        assert_eq!(
            player.next_due(1, 10.0),
            None,
            "the first line waits for frame 2"
        );
        assert_eq!(player.next_due(2, 0.0), Some(Command::Key("M".into())));
        assert_eq!(player.next_due(2, 0.0), Some(Command::Key("V".into())));
        assert_eq!(player.next_due(2, 0.4), None);
        assert_eq!(player.next_due(2, 0.5), Some(Command::Quit));
        assert_eq!(player.next_due(99, 99.0), None);
    }
}
