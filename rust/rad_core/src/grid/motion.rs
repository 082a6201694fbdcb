//! One simultaneous move of every agent, in the exact order of dfa-gym's `TokenEnv.step_env`.
//!
//! 1. **Proposal**: `new_i = pos_i + delta(a_i)` on the torus (also inside layouts); agents that
//!    do not move (`moving[i] == false`) propose their own cell.
//! 2. **Walls**: a proposal onto a cell that blocks *in the previous state* (a wall, or a door
//!    whose button was not pressed after the previous step) is replaced by `pos_i`. A door opened
//!    by a press in this step lets agents through from the next step on.
//! 3. **Collisions**, to a fixed point: while two agents share a cell (reverted agents counting
//!    at `pos`, the others at `new`), every agent on such a cell is reverted. Two agents moving
//!    into one cell both stay; an agent may follow one that leaves; if the leader is blocked the
//!    follower is reverted too, transitively.
//! 4. **Swaps**: any pair with `new_i == pos_j` and `new_j == pos_i` is reverted. (Swaps are not
//!    re-checked for collisions; none can arise, since both cells of a swapping pair were targeted
//!    only by the pair itself, or step 3 would have reverted them.)
//!
//! [`pressed`] is the door rule applied after the move: button `b` is pressed while some agent
//! stands on any of its cells, door cells included, so an agent standing in an open door keeps it
//! open ("hold the door").
//!
//! Agent sets are `u64` bitmasks: at most [`MAX_AGENTS`] agents.

use super::action::DELTAS;
use super::{Cell, Geometry};

/// The largest number of agents a move handles.
pub const MAX_AGENTS: usize = 64;

/// Moves every agent once (steps 1–4 of the module docs) and writes the new cells into `new`.
///
/// `blocked(cell)` says whether `cell` blocks in the previous state; `actions[i]` is an action
/// index below 5 (validated by the caller).
///
/// # Panics
/// If the slices differ in length, there are more than [`MAX_AGENTS`] agents, or an action is 5 or
/// more.
pub fn step(
    geometry: &Geometry,
    blocked: impl Fn(Cell) -> bool,
    pos: &[Cell],
    actions: &[u8],
    moving: &[bool],
    new: &mut [Cell],
) {
    let n = pos.len();
    assert!(n <= MAX_AGENTS && actions.len() == n && moving.len() == n && new.len() == n);
    for i in 0..n {
        new[i] = pos[i];
        if moving[i] {
            let (dr, dc) = DELTAS[usize::from(actions[i])];
            let to = geometry.shift(pos[i], dr, dc);
            if !blocked(to) {
                new[i] = to;
            }
        }
    }
    // Collisions: `reverted` grows until no agent outside it shares a cell.
    let mut reverted = 0u64;
    loop {
        let at = |i: usize| {
            if reverted >> i & 1 == 1 {
                pos[i]
            } else {
                new[i]
            }
        };
        let mut colliding = 0u64;
        for i in 0..n {
            let ci = at(i);
            for j in i + 1..n {
                if ci == at(j) {
                    colliding |= 1 << i | 1 << j;
                }
            }
        }
        if colliding & !reverted == 0 {
            break;
        }
        reverted |= colliding;
    }
    for (i, cell) in new.iter_mut().enumerate() {
        if reverted >> i & 1 == 1 {
            *cell = pos[i];
        }
    }
    // Swaps, judged on one snapshot of the post-collision cells.
    let mut swapped = 0u64;
    for i in 0..n {
        for j in i + 1..n {
            if new[i] == pos[j] && new[j] == pos[i] {
                swapped |= 1 << i | 1 << j;
            }
        }
    }
    for (i, cell) in new.iter_mut().enumerate() {
        if swapped >> i & 1 == 1 {
            *cell = pos[i];
        }
    }
}

/// The door rule: `pressed[b]` becomes whether some agent stands on a cell of button `b`
/// (`button_at(cell)`: the button of a cell, buttons and doors alike).
pub fn pressed(pos: &[Cell], button_at: impl Fn(Cell) -> Option<usize>, pressed: &mut [bool]) {
    pressed.fill(false);
    for &p in pos {
        if let Some(b) = button_at(p) {
            pressed[b] = true;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::action::Action;
    use crate::grid::layout::Layout;

    /// Steps a layout's agents from `pos` by `actions`, with doors from `pressed`.
    fn go(l: &Layout, pos: &[Cell], actions: &[Action], pressed: &[bool]) -> Vec<Cell> {
        let blocked =
            |c: Cell| l.walls()[usize::from(c)] && !l.button_at(c).is_some_and(|b| pressed[b]);
        let a: Vec<u8> = actions.iter().map(|&a| a as u8).collect();
        let mut new = vec![0; pos.len()];
        step(
            &l.geometry(),
            blocked,
            pos,
            &a,
            &vec![true; pos.len()],
            &mut new,
        );
        new
    }

    #[test]
    fn wrap_around_and_walls() {
        let l = Layout::parse("[ A ][   ][ 0 ]\n[   ][   ][   ]\n[ 1 ][   ][ # ]").unwrap();
        let g = l.geometry();
        let up = go(&l, &[0], &[Action::Up], &[]);
        assert_eq!(g.coords(up[0]), (2, 0));
        // LEFT from (2, 0) wraps onto the wall at (2, 2): blocked.
        assert_eq!(go(&l, &up, &[Action::Left], &[]), up);
    }

    #[test]
    fn swaps_and_shared_targets_block() {
        let l = Layout::parse("[ A ][ B ][ 0 ]").unwrap();
        assert_eq!(
            go(&l, &[0, 1], &[Action::Right, Action::Left], &[]),
            vec![0, 1]
        );
        let l = Layout::parse("[ A ][   ][ B ]").unwrap();
        assert_eq!(
            go(&l, &[0, 2], &[Action::Right, Action::Left], &[]),
            vec![0, 2]
        );
    }

    #[test]
    fn followers_move_and_chains_revert() {
        let l = Layout::parse("[ A ][ B ][   ][ # ]").unwrap();
        let once = go(&l, &[0, 1], &[Action::Right, Action::Right], &[]);
        assert_eq!(once, vec![1, 2]);
        let twice = go(&l, &once, &[Action::Right, Action::Right], &[]);
        assert_eq!(twice, vec![1, 2]);
    }

    #[test]
    fn doors_open_from_the_previous_state_and_hold() {
        let l = Layout::parse("[ A ][ a ][ # ][ 0 ]\n[ B ][   ][#,a][   ]").unwrap();
        let g = l.geometry();
        let mut p = vec![false];
        // A steps onto the button; B cannot enter the door in the same step.
        let pos = go(&l, &[0, 4], &[Action::Right, Action::Right], &p);
        assert_eq!(pos, vec![1, 5]);
        pressed(&pos, |c| l.button_at(c), &mut p);
        assert!(p[0]);
        // Now B enters the open door while A stays.
        let pos = go(&l, &pos, &[Action::Noop, Action::Right], &p);
        assert_eq!(g.coords(pos[1]), (1, 2));
        // A leaves the button: B, standing in the door, keeps it open.
        let pos = go(&l, &pos, &[Action::Left, Action::Noop], &p);
        pressed(&pos, |c| l.button_at(c), &mut p);
        assert!(p[0]);
        // B walks through; the door closes behind it and blocks the way back.
        let pos = go(&l, &pos, &[Action::Noop, Action::Right], &p);
        pressed(&pos, |c| l.button_at(c), &mut p);
        assert!(!p[0]);
        assert_eq!(go(&l, &pos, &[Action::Noop, Action::Left], &p), pos);
    }
}
