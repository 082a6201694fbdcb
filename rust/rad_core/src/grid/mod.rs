//! Grid worlds: layouts, actions and the movement rules of dfa-gym's `TokenEnv`.
//!
//! # Overview
//! - [`layout`]: [`Layout`](layout::Layout), a static map (walls, doors, buttons, token cells,
//!   agent starts) parsed from dfa-gym's bracket-cell text, the named layouts of ACC-MARL and
//!   dfa-gym, and random token maps.
//! - [`action`]: [`Action`](action::Action) in dfa-gym's order (DOWN, RIGHT, UP, LEFT, NOOP).
//! - [`motion`]: one simultaneous move of every agent — wrap-around, walls, collisions resolved
//!   to a fixed point, swaps — and the door rule, as pure functions over cell indices.
//!
//! The environment that puts these together with DFA tasks is
//! [`env::buttons`](crate::env::buttons).
//!
//! Cells are `row * width + col` indices ([`Cell`]); the grid is a torus for movement (also when a
//! layout is given, as in dfa-gym), so enclosing walls are what keeps agents in.
//!
//! # Example: parse a layout and move
//! ```
//! use rad_core::grid::{action::Action, layout::Layout, motion};
//! let l = Layout::parse("[ A ][   ][ 0 ]\n[   ][   ][   ]\n[ 1 ][   ][ # ]").unwrap();
//! assert_eq!((l.height(), l.width(), l.n_agents(), l.n_tokens()), (3, 3, 1, 2));
//! // UP from (0, 0) wraps around to (2, 0).
//! let mut new = [0u16];
//! let blocked = |c: u16| l.walls()[usize::from(c)];
//! motion::step(&l.geometry(), blocked, &[0], &[Action::Up as u8], &[true], &mut new);
//! assert_eq!(new[0], 6);
//! ```

pub mod action;
pub mod layout;
pub mod motion;

/// A cell index `row * width + col`.
pub type Cell = u16;

/// The largest number of cells of a grid (cells are stored as `u16`).
pub const MAX_CELLS: usize = 1 << 16;

/// Height and width of a grid, with the torus arithmetic every module uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Geometry {
    /// Number of rows `H`.
    pub height: usize,
    /// Number of columns `W`.
    pub width: usize,
}

impl Geometry {
    /// Number of cells `H * W`.
    #[must_use]
    pub fn cells(&self) -> usize {
        self.height * self.width
    }

    /// The cell at `(row, col)`.
    #[must_use]
    pub fn cell(&self, row: usize, col: usize) -> Cell {
        (row * self.width + col) as Cell
    }

    /// `(row, col)` of a cell.
    #[must_use]
    pub fn coords(&self, cell: Cell) -> (usize, usize) {
        let c = usize::from(cell);
        (c / self.width, c % self.width)
    }

    /// The cell reached from `cell` by `(dr, dc)` on the torus.
    #[must_use]
    pub fn shift(&self, cell: Cell, dr: i32, dc: i32) -> Cell {
        let (r, c) = self.coords(cell);
        let (h, w) = (self.height as i32, self.width as i32);
        let r = (r as i32 + dr).rem_euclid(h) as usize;
        let c = (c as i32 + dc).rem_euclid(w) as usize;
        self.cell(r, c)
    }

    /// Index of `cell` in the egocentric plane of an agent at `origin` (which sits at `(0, 0)`).
    #[inline]
    #[must_use]
    pub fn relative(&self, cell: Cell, origin: Cell) -> usize {
        let (r, c) = self.coords(cell);
        let (or, oc) = self.coords(origin);
        let dr = if r >= or {
            r - or
        } else {
            r + self.height - or
        };
        let dc = if c >= oc { c - oc } else { c + self.width - oc };
        dr * self.width + dc
    }
}
