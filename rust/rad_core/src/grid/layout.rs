//! Static maps of the buttons-and-rooms worlds: parsed from text, named, or drawn at random.
//!
//! # Grammar (dfa-gym `TokenEnv.parse`)
//! A layout is a grid of cells written `[ ... ]`, one row per line. Lines are stripped, lines
//! without cells are dropped, and text outside brackets is ignored (so dfa-gym's commented
//! layouts, `# [ 8 ][   ]...`, parse as they are). A cell's content is split on `,`; each part
//! (stripped) is one of
//! - `#`: a wall;
//! - an uppercase letter `A`..`Z`: the start of agent 0..25;
//! - a non-negative integer: a token (a proposition) with that id;
//! - a lowercase letter `a`..`z`: a button with that id. `[#,a]` is a **door** of button `a`: a
//!   wall that is open while some agent stands on any cell of button `a` (door cells included).
//!
//! Allowed in one cell: wall + button (a door), agent + button, agent + token. Refused, with an
//! error naming the row and column (both counted from 0 over the parsed rows and cells): ragged
//! rows, an unclosed `[`, unknown content, two of a kind in one cell, wall + agent, wall + token,
//! token + button, a duplicate agent letter, agent letters with a gap (`A`, `C` without `B`), and a
//! layout without agents.
//!
//! Differences from dfa-gym, which accepts some of these silently: unknown content and gaps in
//! the agent letters are errors (dfa-gym ignores the former and leaves the missing agent at
//! `(−1, −1)`); parts are stripped (dfa-gym reads `[#, a]` as a wall only); token ids are ASCII
//! digits (dfa-gym takes whatever `int()` accepts, including `-1`, which it then drops).
//!
//! `n_tokens` is the largest token id + 1 and `n_buttons` the largest button id + 1; ids that do
//! not occur have no cells.

use rand::RngExt;

use super::{Cell, Geometry, MAX_CELLS};
use crate::error::{Error, Result};
use crate::rng::Rng;

/// The largest number of agents of a layout (one per uppercase letter).
pub const MAX_LAYOUT_AGENTS: usize = 26;

/// The named layouts: the four of ACC-MARL, then every other layout of dfa-gym (verbatim; the
/// last, from dfa-gym's first commit, transcribed from its pre-bracket dotted syntax).
pub const NAMED: [(&str, &str); 15] = [
    (
        "2buttons_2agents",
        include_str!("layouts/2buttons_2agents.txt"),
    ),
    ("2rooms_2agents", include_str!("layouts/2rooms_2agents.txt")),
    (
        "4buttons_4agents",
        include_str!("layouts/4buttons_4agents.txt"),
    ),
    ("4rooms_4agents", include_str!("layouts/4rooms_4agents.txt")),
    ("dfa_gym_readme", include_str!("layouts/dfa_gym_readme.txt")),
    (
        "dfa_gym_parse_example",
        include_str!("layouts/dfa_gym_parse_example.txt"),
    ),
    ("dfa_gym_test_1", include_str!("layouts/dfa_gym_test_1.txt")),
    ("dfa_gym_test_2", include_str!("layouts/dfa_gym_test_2.txt")),
    ("dfa_gym_test_3", include_str!("layouts/dfa_gym_test_3.txt")),
    ("dfa_gym_test_4", include_str!("layouts/dfa_gym_test_4.txt")),
    (
        "dfa_gym_utils_1",
        include_str!("layouts/dfa_gym_utils_1.txt"),
    ),
    (
        "dfa_gym_utils_2",
        include_str!("layouts/dfa_gym_utils_2.txt"),
    ),
    (
        "dfa_gym_utils_3",
        include_str!("layouts/dfa_gym_utils_3.txt"),
    ),
    (
        "dfa_gym_utils_4",
        include_str!("layouts/dfa_gym_utils_4.txt"),
    ),
    (
        "dfa_gym_legacy_efe7010",
        include_str!("layouts/dfa_gym_legacy_efe7010.txt"),
    ),
];

/// The text of a named layout.
#[must_use]
pub fn named_text(name: &str) -> Option<&'static str> {
    NAMED.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// A static map: walls (doors included), buttons, token cells and agent starts.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    geometry: Geometry,
    walls: Vec<bool>,
    wall_cells: Vec<Cell>,
    agents: Vec<Cell>,
    tokens: Vec<Vec<Cell>>,
    buttons: Vec<Vec<Cell>>,
    token_at: Vec<i16>,
    button_at: Vec<i8>,
}

fn at(row: usize, col: usize, msg: impl std::fmt::Display) -> Error {
    Error::invalid("layout", format!("row {row}, column {col}: {msg}"))
}

#[derive(Default)]
struct CellContent {
    wall: bool,
    agent: Option<usize>,
    token: Option<usize>,
    button: Option<usize>,
}

fn parse_cell(text: &str, row: usize, col: usize) -> Result<CellContent> {
    let mut cell = CellContent::default();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let b = part.as_bytes();
        if part == "#" {
            if cell.wall {
                return Err(at(row, col, "two walls in one cell"));
            }
            cell.wall = true;
        } else if b.len() == 1 && b[0].is_ascii_uppercase() {
            if cell.agent.is_some() {
                return Err(at(row, col, "two agents in one cell"));
            }
            cell.agent = Some(usize::from(b[0] - b'A'));
        } else if b.len() == 1 && b[0].is_ascii_lowercase() {
            if cell.button.is_some() {
                return Err(at(row, col, "two buttons in one cell"));
            }
            cell.button = Some(usize::from(b[0] - b'a'));
        } else if b.iter().all(u8::is_ascii_digit) {
            if cell.token.is_some() {
                return Err(at(row, col, "two tokens in one cell"));
            }
            let id = part
                .parse::<usize>()
                .ok()
                .filter(|&t| t < crate::dfa::MAX_TOKENS)
                .ok_or_else(|| {
                    at(
                        row,
                        col,
                        format!("token id {part} is above {}", crate::dfa::MAX_TOKENS - 1),
                    )
                })?;
            cell.token = Some(id);
        } else {
            return Err(at(
                row,
                col,
                format!(
                    "unknown cell content {part:?} (expected '#', an agent A-Z, a token id \
                     0, 1, ... or a button a-z, separated by commas)"
                ),
            ));
        }
    }
    if cell.wall && cell.agent.is_some() {
        return Err(at(row, col, "an agent cannot start on a wall"));
    }
    if cell.wall && cell.token.is_some() {
        return Err(at(row, col, "a token cannot lie on a wall"));
    }
    if cell.token.is_some() && cell.button.is_some() {
        return Err(at(row, col, "a token and a button cannot share a cell"));
    }
    Ok(cell)
}

/// Splits a layout text into rows of cell contents.
fn cells_of(text: &str) -> Result<Vec<Vec<&str>>> {
    let mut rows = Vec::new();
    for line in text.lines().map(str::trim) {
        let mut cells = Vec::new();
        let mut rest = line;
        while let Some(open) = rest.find('[') {
            let after = &rest[open + 1..];
            let close = after
                .find(']')
                .ok_or_else(|| at(rows.len(), cells.len(), "missing closing ']' for this cell"))?;
            cells.push(&after[..close]);
            rest = &after[close + 1..];
        }
        if !cells.is_empty() {
            rows.push(cells);
        }
    }
    Ok(rows)
}

impl Layout {
    /// Parses the bracket-cell text of dfa-gym (see the module docs for the grammar).
    ///
    /// # Errors
    /// [`Error::Invalid`] (argument `layout`) naming the row and column at fault.
    pub fn parse(text: &str) -> Result<Self> {
        let rows = cells_of(text)?;
        let (h, w) = match rows.first() {
            Some(r) => (rows.len(), r.len()),
            None => {
                return Err(Error::invalid(
                    "layout",
                    "no cells: write one row of '[ ... ]' cells per line",
                ))
            }
        };
        if let Some((r, row)) = rows.iter().enumerate().find(|(_, row)| row.len() != w) {
            return Err(at(
                r,
                row.len().min(w),
                format!("row {r} has {} cells but row 0 has {w}", row.len()),
            ));
        }
        if h * w > MAX_CELLS {
            return Err(Error::invalid(
                "layout",
                format!("{h} x {w} cells is more than {MAX_CELLS}"),
            ));
        }
        let geometry = Geometry {
            height: h,
            width: w,
        };
        let mut walls = vec![false; h * w];
        let mut agents: Vec<Option<(Cell, usize, usize)>> = vec![None; MAX_LAYOUT_AGENTS];
        let mut tokens: Vec<Vec<Cell>> = Vec::new();
        let mut buttons: Vec<Vec<Cell>> = Vec::new();
        for (r, row) in rows.iter().enumerate() {
            for (c, text) in row.iter().enumerate() {
                let cell = parse_cell(text, r, c)?;
                let here = geometry.cell(r, c);
                walls[usize::from(here)] = cell.wall;
                if let Some(a) = cell.agent {
                    if let Some((_, r0, c0)) = agents[a] {
                        return Err(at(
                            r,
                            c,
                            format!(
                                "agent {} is already placed at row {r0}, column {c0}",
                                char::from(b'A' + a as u8)
                            ),
                        ));
                    }
                    agents[a] = Some((here, r, c));
                }
                if let Some(t) = cell.token {
                    if tokens.len() <= t {
                        tokens.resize(t + 1, Vec::new());
                    }
                    tokens[t].push(here);
                }
                if let Some(b) = cell.button {
                    if buttons.len() <= b {
                        buttons.resize(b + 1, Vec::new());
                    }
                    buttons[b].push(here);
                }
            }
        }
        let n_agents = agents
            .iter()
            .rposition(Option::is_some)
            .map_or(0, |i| i + 1);
        if n_agents == 0 {
            return Err(Error::invalid(
                "layout",
                "no agents: place at least agent A (uppercase letters A, B, ... mark agent starts)",
            ));
        }
        if let Some(gap) = agents[..n_agents].iter().position(Option::is_none) {
            let last = agents[n_agents - 1].expect("the last agent is placed");
            return Err(at(
                last.1,
                last.2,
                format!(
                    "agent {} is placed but agent {} is missing (agents are A, B, ... without gaps)",
                    char::from(b'A' + (n_agents - 1) as u8),
                    char::from(b'A' + gap as u8)
                ),
            ));
        }
        let agents = agents[..n_agents]
            .iter()
            .map(|a| a.expect("no gaps").0)
            .collect();
        Ok(Self::build(geometry, walls, agents, tokens, buttons))
    }

    /// The named layout `name` (see [`NAMED`]), parsed.
    ///
    /// # Errors
    /// [`Error::Invalid`] (argument `layout`) for an unknown name.
    pub fn named(name: &str) -> Result<Self> {
        let text = named_text(name).ok_or_else(|| {
            let names: Vec<&str> = NAMED.iter().map(|(n, _)| *n).collect();
            Error::invalid(
                "layout",
                format!(
                    "unknown layout name {name:?}; expected a layout text or one of {}",
                    names.join(", ")
                ),
            )
        })?;
        Self::parse(text)
    }

    /// A wall-less map with agents and `n_token_repeat` copies of each of `n_tokens` tokens on
    /// distinct random cells (dfa-gym's random-map mode; [`sample_random_map`] draws it).
    ///
    /// # Errors
    /// [`Error::Invalid`] if the items do not fit ([`check_random_map`]).
    pub fn random(
        geometry: Geometry,
        n_agents: usize,
        n_tokens: usize,
        n_token_repeat: usize,
        rng: &mut Rng,
    ) -> Result<Self> {
        check_random_map(geometry, n_agents, n_tokens, n_token_repeat)?;
        let mut perm = Vec::new();
        let mut agents = vec![0; n_agents];
        let mut token_cells = vec![0; n_tokens * n_token_repeat];
        sample_random_map(geometry, rng, &mut perm, &mut agents, &mut token_cells);
        let tokens = token_cells
            .chunks(n_token_repeat.max(1))
            .take(n_tokens)
            .map(<[Cell]>::to_vec)
            .collect::<Vec<_>>();
        let tokens = if n_token_repeat == 0 {
            vec![Vec::new(); n_tokens]
        } else {
            tokens
        };
        Ok(Self::build(
            geometry,
            vec![false; geometry.cells()],
            agents,
            tokens,
            Vec::new(),
        ))
    }

    fn build(
        geometry: Geometry,
        walls: Vec<bool>,
        agents: Vec<Cell>,
        mut tokens: Vec<Vec<Cell>>,
        mut buttons: Vec<Vec<Cell>>,
    ) -> Self {
        let n = geometry.cells();
        for t in &mut tokens {
            t.sort_unstable();
        }
        for b in &mut buttons {
            b.sort_unstable();
        }
        let mut token_at = vec![-1i16; n];
        for (k, cells) in tokens.iter().enumerate() {
            for &c in cells {
                token_at[usize::from(c)] = k as i16;
            }
        }
        let mut button_at = vec![-1i8; n];
        for (b, cells) in buttons.iter().enumerate() {
            for &c in cells {
                button_at[usize::from(c)] = b as i8;
            }
        }
        let wall_cells = (0..n).filter(|&c| walls[c]).map(|c| c as Cell).collect();
        Self {
            geometry,
            walls,
            wall_cells,
            agents,
            tokens,
            buttons,
            token_at,
            button_at,
        }
    }

    /// Height and width.
    #[must_use]
    pub fn geometry(&self) -> Geometry {
        self.geometry
    }

    /// Number of rows.
    #[must_use]
    pub fn height(&self) -> usize {
        self.geometry.height
    }

    /// Number of columns.
    #[must_use]
    pub fn width(&self) -> usize {
        self.geometry.width
    }

    /// Whether each cell is a wall (doors included), row-major.
    #[must_use]
    pub fn walls(&self) -> &[bool] {
        &self.walls
    }

    /// The wall cells (doors included), in row-major order.
    #[must_use]
    pub fn wall_cells(&self) -> &[Cell] {
        &self.wall_cells
    }

    /// Number of agents.
    #[must_use]
    pub fn n_agents(&self) -> usize {
        self.agents.len()
    }

    /// The start cell of each agent.
    #[must_use]
    pub fn agents(&self) -> &[Cell] {
        &self.agents
    }

    /// Number of token ids (largest id + 1).
    #[must_use]
    pub fn n_tokens(&self) -> usize {
        self.tokens.len()
    }

    /// The cells of token `k`, row-major.
    #[must_use]
    pub fn token_cells(&self, k: usize) -> &[Cell] {
        &self.tokens[k]
    }

    /// The largest number of cells of one token (dfa-gym's `n_token_repeat`).
    #[must_use]
    pub fn token_repeat(&self) -> usize {
        self.tokens.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// The token on `cell`, if any.
    #[must_use]
    pub fn token_at(&self, cell: Cell) -> Option<usize> {
        usize::try_from(self.token_at[usize::from(cell)]).ok()
    }

    /// Number of button ids (largest id + 1).
    #[must_use]
    pub fn n_buttons(&self) -> usize {
        self.buttons.len()
    }

    /// The cells of button `b`, doors included, row-major.
    #[must_use]
    pub fn button_cells(&self, b: usize) -> &[Cell] {
        &self.buttons[b]
    }

    /// The largest number of cells of one button, doors included (dfa-gym's `n_button_repeat`).
    #[must_use]
    pub fn button_repeat(&self) -> usize {
        self.buttons.iter().map(Vec::len).max().unwrap_or(0)
    }

    /// The button of `cell` (a pressable button or a door), if any.
    #[must_use]
    pub fn button_at(&self, cell: Cell) -> Option<usize> {
        usize::try_from(self.button_at[usize::from(cell)]).ok()
    }

    /// Whether `cell` is a door (a wall that belongs to a button).
    #[must_use]
    pub fn is_door(&self, cell: Cell) -> bool {
        self.walls[usize::from(cell)] && self.button_at[usize::from(cell)] >= 0
    }
}

/// Checks that `n_agents` agents and `n_tokens * n_token_repeat` tokens fit on distinct cells.
///
/// # Errors
/// [`Error::Invalid`] naming the bound.
pub fn check_random_map(
    geometry: Geometry,
    n_agents: usize,
    n_tokens: usize,
    n_token_repeat: usize,
) -> Result<()> {
    let (h, w) = (geometry.height, geometry.width);
    if h == 0 || w == 0 || h * w > MAX_CELLS {
        return Err(Error::invalid(
            "grid_shape",
            format!("must have 1..={MAX_CELLS} cells, got {h} x {w}"),
        ));
    }
    if n_agents == 0 {
        return Err(Error::invalid("n_agents", "must be at least 1"));
    }
    if n_tokens > crate::dfa::MAX_TOKENS {
        return Err(Error::invalid(
            "n_tokens",
            format!("must be at most {}, got {n_tokens}", crate::dfa::MAX_TOKENS),
        ));
    }
    let items = n_tokens
        .checked_mul(n_token_repeat)
        .and_then(|t| t.checked_add(n_agents));
    if items.is_none_or(|i| i > h * w) {
        return Err(Error::invalid(
            "grid_shape",
            format!(
                "{h} x {w} = {} cells cannot hold {n_agents} agents and {n_tokens} x \
                 {n_token_repeat} tokens on distinct cells",
                h * w
            ),
        ));
    }
    Ok(())
}

/// Draws a random map as dfa-gym does: one uniform permutation of all cells; its first
/// `agents.len()` cells are the agents, the next `tokens.len()` the tokens, token-major
/// (`tokens[k * repeat + j]` is copy `j` of token `k`).
///
/// `perm` is scratch (resized to the number of cells; nothing is allocated once it has grown).
/// The counts must have passed [`check_random_map`].
pub fn sample_random_map(
    geometry: Geometry,
    rng: &mut Rng,
    perm: &mut Vec<Cell>,
    agents: &mut [Cell],
    tokens: &mut [Cell],
) {
    let n = geometry.cells();
    perm.clear();
    perm.extend((0..n).map(|c| c as Cell));
    // A partial Fisher–Yates shuffle: the first m entries are a uniform random m-subset in a
    // uniform random order, which is all the map needs.
    let m = agents.len() + tokens.len();
    for i in 0..m {
        let j = rng.random_range(i..n);
        perm.swap(i, j);
    }
    agents.copy_from_slice(&perm[..agents.len()]);
    tokens.copy_from_slice(&perm[agents.len()..m]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng;

    fn err(text: &str) -> String {
        Layout::parse(text).unwrap_err().to_string()
    }

    #[test]
    fn acc_marl_layouts_match_the_notes() {
        // (grid, agents, n_tokens, token repeat, buttons, button repeat, wall cells)
        let want = [
            (
                "2buttons_2agents",
                (9, 9),
                vec![(2, 0), (6, 0)],
                10,
                2,
                2,
                6,
                27,
            ),
            (
                "2rooms_2agents",
                (9, 9),
                vec![(4, 3), (4, 5)],
                10,
                1,
                1,
                3,
                39,
            ),
            (
                "4buttons_4agents",
                (9, 17),
                vec![(1, 8), (3, 8), (5, 8), (7, 8)],
                10,
                3,
                4,
                6,
                54,
            ),
            (
                "4rooms_4agents",
                (9, 17),
                vec![(4, 3), (3, 6), (5, 10), (4, 13)],
                10,
                2,
                1,
                7,
                69,
            ),
        ];
        for (name, (h, w), agents, k, rep, b, brep, walls) in want {
            let l = Layout::named(name).unwrap();
            assert_eq!((l.height(), l.width()), (h, w), "{name}");
            let got: Vec<_> = l.agents().iter().map(|&c| l.geometry().coords(c)).collect();
            assert_eq!(got, agents, "{name}");
            assert_eq!(l.n_tokens(), k, "{name}");
            assert_eq!(l.token_repeat(), rep, "{name}");
            assert_eq!(l.n_buttons(), b, "{name}");
            assert_eq!(l.button_repeat(), brep, "{name}");
            assert_eq!(l.wall_cells().len(), walls, "{name}");
        }
        let rooms = Layout::named("4rooms_4agents").unwrap();
        let g = rooms.geometry();
        let a: Vec<_> = rooms.button_cells(0).iter().map(|&c| g.coords(c)).collect();
        assert_eq!(
            a,
            vec![(3, 10), (4, 1), (4, 4), (4, 8), (4, 12), (4, 15), (5, 6)]
        );
        let doors: Vec<_> = rooms
            .button_cells(0)
            .iter()
            .filter(|&&c| rooms.is_door(c))
            .map(|&c| g.coords(c))
            .collect();
        assert_eq!(doors, vec![(4, 4), (4, 8), (4, 12)]);
    }

    #[test]
    fn every_named_layout_parses_and_aliases_agree() {
        for (name, _) in NAMED {
            Layout::named(name).unwrap();
        }
        let same = |a: &str, b: &str| {
            assert_eq!(
                Layout::named(a).unwrap(),
                Layout::named(b).unwrap(),
                "{a} {b}"
            );
        };
        same("dfa_gym_readme", "2buttons_2agents");
        same("dfa_gym_utils_1", "4buttons_4agents");
        same("dfa_gym_utils_2", "4rooms_4agents");
        same("dfa_gym_utils_3", "2buttons_2agents");
        same("dfa_gym_utils_4", "2rooms_2agents");
        assert!(Layout::named("nope")
            .unwrap_err()
            .to_string()
            .contains("2rooms_2agents"));
    }

    #[test]
    fn malformed_layouts_name_row_and_column() {
        assert!(err("[ A ][   ]\n[   ]").contains("row 1, column 1"));
        assert!(err("[ A ][ xy ]").contains("row 0, column 1: unknown cell content \"xy\""));
        assert!(err("[ A ][   ]\n[   ][#,B]").contains("row 1, column 1: an agent cannot start"));
        assert!(err("[ A ][ A ]")
            .contains("row 0, column 1: agent A is already placed at row 0, column 0"));
        assert!(err("[ # ][ 0 ]").contains("no agents"));
        assert!(err("[ A ][ C ]").contains("agent B is missing"));
        assert!(err("[ A ][ #,0 ]").contains("column 1: a token cannot lie on a wall"));
        assert!(err("[ A ][ 0,a ]").contains("column 1: a token and a button"));
        assert!(err("[ A ][ 0,1 ]").contains("two tokens"));
        assert!(err("[ A ][ 1").contains("row 0, column 1: missing closing"));
        assert!(err("").contains("no cells"));
        assert!(err("[ A ][ -1 ]").contains("unknown cell content \"-1\""));
    }

    #[test]
    fn grammar_details() {
        let l = Layout::parse("# comment [ A ,a][#, a]\n\n   [ 12 ][  B ]  trailing").unwrap();
        assert_eq!((l.height(), l.width(), l.n_agents()), (2, 2, 2));
        assert_eq!(l.n_tokens(), 13);
        assert_eq!(l.token_cells(12), &[2]);
        assert!(l.token_cells(3).is_empty());
        assert_eq!(l.button_cells(0), &[0, 1]);
        assert!(l.is_door(1) && !l.is_door(0));
        assert_eq!(l.token_at(2), Some(12));
        assert_eq!(l.button_at(3), None);
    }

    #[test]
    fn random_maps_put_items_on_distinct_cells() {
        let g = Geometry {
            height: 7,
            width: 7,
        };
        for s in 0..50 {
            let l = Layout::random(g, 3, 10, 2, &mut rng::stream(s, 0)).unwrap();
            let mut cells: Vec<Cell> = l.agents().to_vec();
            for k in 0..10 {
                assert_eq!(l.token_cells(k).len(), 2);
                cells.extend_from_slice(l.token_cells(k));
            }
            cells.sort_unstable();
            cells.dedup();
            assert_eq!(cells.len(), 23);
        }
        assert!(Layout::random(g, 30, 10, 2, &mut rng::stream(0, 0)).is_err());
        assert!(Layout::random(g, 0, 10, 2, &mut rng::stream(0, 0)).is_err());
    }
}
