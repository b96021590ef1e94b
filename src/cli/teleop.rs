//! Keyboard teleoperation in a terminal, the paper's way of recording demonstrations: each
//! tick takes the last motion key pressed since the previous tick (hold a key and the arm
//! steps once per tick), space toggles the suction cup, `q` ends the episode.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use crate::capture::Frame;
use crate::engine::{StepError, Timings};
use crate::pipeline::{Brain, Decision};
use crate::robot::Gripper;

/// The keys, as `--help` and the prompt print them.
pub const KEYS: &str = "w/s or ↑/↓: away from / toward the base (x)   a/d or ←/→: left / right (y)   \
r/f: up / down (z)   space: suction on/off   q: end the episode   Ctrl-C: stop recording";

/// What a key asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// One step along dx, dy, dz.
    Step([i32; 3]),
    /// Flip the suction cup.
    ToggleGripper,
    /// End this episode.
    EndEpisode,
    /// Stop recording altogether.
    Quit,
}

/// The command a key press means, if any. The image's up is the arm's +x (away from the
/// base) and its left the arm's +y, so the arrows move the tip the way it moves on screen.
pub fn command(key: KeyEvent) -> Option<Command> {
    if key.kind == KeyEventKind::Release {
        return None;
    }
    if key.modifiers.contains(KeyModifiers::CONTROL) && key.code == KeyCode::Char('c') {
        return Some(Command::Quit);
    }
    Some(match key.code {
        KeyCode::Up | KeyCode::Char('w') => Command::Step([1, 0, 0]),
        KeyCode::Down | KeyCode::Char('s') => Command::Step([-1, 0, 0]),
        KeyCode::Left | KeyCode::Char('a') => Command::Step([0, 1, 0]),
        KeyCode::Right | KeyCode::Char('d') => Command::Step([0, -1, 0]),
        KeyCode::Char('r') | KeyCode::PageUp => Command::Step([0, 0, 1]),
        KeyCode::Char('f') | KeyCode::PageDown => Command::Step([0, 0, -1]),
        KeyCode::Char(' ') => Command::ToggleGripper,
        KeyCode::Char('q') | KeyCode::Esc => Command::EndEpisode,
        _ => return None,
    })
}

/// The operator at the keyboard as the pipeline's model.
pub struct TeleopBrain {
    gripper: Gripper,
    /// The camera drawn in the terminal each tick (none in tests).
    pub view: Option<Arc<super::term_view::TermView>>,
    /// Set when the operator ends the episode (the episode runner stops the loop).
    pub end_episode: Arc<AtomicBool>,
    /// Set on Ctrl-C.
    pub quit: Arc<AtomicBool>,
}

impl TeleopBrain {
    /// An operator starting with the suction off.
    pub fn new(end_episode: Arc<AtomicBool>, quit: Arc<AtomicBool>) -> TeleopBrain {
        TeleopBrain { gripper: Gripper::Open, view: None, end_episode, quit }
    }

    /// Folds the keys pressed since the last tick into this tick's decision.
    pub fn apply(&mut self, commands: impl IntoIterator<Item = Command>) -> [i32; 3] {
        let mut steps = [0; 3];
        for c in commands {
            match c {
                Command::Step(s) => steps = s,
                Command::ToggleGripper => {
                    self.gripper = if self.gripper == Gripper::Open { Gripper::Closed } else { Gripper::Open }
                }
                Command::EndEpisode => self.end_episode.store(true, Ordering::Release),
                Command::Quit => {
                    self.quit.store(true, Ordering::Release);
                    self.end_episode.store(true, Ordering::Release);
                }
            }
        }
        steps
    }
}

impl Brain for TeleopBrain {
    fn decide(&mut self, frame: &Frame, _state: &[f32]) -> Result<Decision, StepError> {
        if let Some(view) = &self.view {
            view.show(&frame.rgb, frame.width, frame.height);
        }
        let mut pressed = Vec::new();
        // Raw mode is on (see [`RawMode`]); a terminal error reads as no key.
        while event::poll(Duration::ZERO).unwrap_or(false) {
            if let Ok(Event::Key(k)) = event::read() {
                pressed.extend(command(k));
            }
        }
        let steps = self.apply(pressed);
        Ok(Decision { steps, gripper: self.gripper, f: [0.5, 0.5], timings: Timings::default() })
    }
}

/// The terminal in raw mode (keys arrive one by one, unechoed) for as long as this lives.
#[derive(Debug)]
pub struct RawMode(());

impl RawMode {
    /// Enters raw mode; fails when standard input is not a terminal.
    pub fn enter() -> std::io::Result<RawMode> {
        crossterm::terminal::enable_raw_mode()?;
        Ok(RawMode(()))
    }
}

impl Drop for RawMode {
    fn drop(&mut self) {
        let _ = crossterm::terminal::disable_raw_mode();
    }
}
