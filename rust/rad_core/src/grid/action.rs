//! The five actions of dfa-gym's `TokenEnv`, in its order.

use crate::error::{Error, Result};

/// One agent's move. The discriminants are the action indices of the environments.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Action {
    /// Row + 1.
    Down = 0,
    /// Column + 1.
    Right = 1,
    /// Row − 1.
    Up = 2,
    /// Column − 1.
    Left = 3,
    /// Stay.
    Noop = 4,
}

/// Number of actions.
pub const N_ACTIONS: usize = 5;

/// `(d_row, d_col)` of each action, indexed by its discriminant (dfa-gym `ACTION_MAP`).
pub const DELTAS: [(i32, i32); N_ACTIONS] = [(1, 0), (0, 1), (-1, 0), (0, -1), (0, 0)];

/// The names of the actions, indexed by discriminant.
pub const NAMES: [&str; N_ACTIONS] = ["down", "right", "up", "left", "noop"];

impl Action {
    /// Every action, in index order.
    pub const ALL: [Action; N_ACTIONS] = [
        Action::Down,
        Action::Right,
        Action::Up,
        Action::Left,
        Action::Noop,
    ];

    /// The action of index `i`.
    ///
    /// # Errors
    /// [`Error::Invalid`] (argument `actions`) if `i` is not in `0..5`.
    pub fn from_index(i: i64) -> Result<Self> {
        usize::try_from(i)
            .ok()
            .and_then(|i| Self::ALL.get(i).copied())
            .ok_or_else(|| {
                Error::invalid(
                    "actions",
                    format!("action {i} is outside 0..{N_ACTIONS} (down, right, up, left, noop)"),
                )
            })
    }

    /// `(d_row, d_col)`.
    #[must_use]
    pub fn delta(self) -> (i32, i32) {
        DELTAS[self as usize]
    }

    /// The lowercase name.
    #[must_use]
    pub fn name(self) -> &'static str {
        NAMES[self as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_order_is_dfa_gym() {
        assert_eq!(Action::from_index(0).unwrap(), Action::Down);
        assert_eq!(Action::from_index(4).unwrap(), Action::Noop);
        assert_eq!(Action::Up.delta(), (-1, 0));
        assert_eq!(Action::Left.name(), "left");
        assert!(Action::from_index(5).is_err());
        assert!(Action::from_index(-1).is_err());
    }
}
