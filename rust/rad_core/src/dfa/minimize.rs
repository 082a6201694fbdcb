//! Minimisation to the canonical form, and the prune-and-renumber step of progression.
//!
//! Both functions work on any table given as closures, so the dense [`Dfa`](super::Dfa) and the
//! padded `u8` rows of [`batch`](super::batch) share one implementation. They leave their result
//! in a [`Scratch`]: `rep[j]` is an old state standing for new state `j`, and `map[old]` is the
//! new state of every reachable old state. The caller writes the new table from those.
//!
//! Canonical numbering: the start is 0, then states are numbered in the order a breadth-first
//! search from the start discovers them, visiting tokens `0, 1, …` in order. On a minimal DFA
//! this order is a function of the language alone, so bisimilar DFAs get identical tables.
//!
//! Two refinements compute the same partition (the coarsest one, Myhill–Nerode on the
//! reachable states), so the canonical numbering does not depend on which one ran:
//! - Moore's, sorting states by signature each round: fastest on the small DFAs of tasks and
//!   environments, but `O(n² k log n)` in the worst case (a chain needs `n` rounds);
//! - Valmari and Lehtinen's partition refinement (Hopcroft's "smaller half" on blocks and on
//!   sets of transitions), `O(n k log n)`, above [`MOORE_MAX_STATES`] reachable states.

use crate::error::{Error, Result};

/// Up to this many reachable states, minimisation uses Moore's refinement (module docs).
pub const MOORE_MAX_STATES: usize = 64;

/// Long loops ask the interrupt callback whether to stop every this many steps.
const INTERRUPT_EVERY: usize = 1 << 16;

/// A callback that long computations call every so often; `true` stops them with
/// [`Error::Interrupted`] (the Python binding runs pending signal handlers here, so Ctrl-C works).
pub type Interrupt<'a> = &'a mut dyn FnMut() -> bool;

/// An [`Interrupt`] that never stops.
pub fn never() -> impl FnMut() -> bool {
    || false
}

/// Reusable buffers, so that hot loops minimise without allocating.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    /// `rep[j]`: an old state represented by new state `j`.
    pub rep: Vec<u32>,
    /// `map[old]`: the new state of reachable state `old` (`u32::MAX` if unreachable).
    pub map: Vec<u32>,
    order: Vec<u32>,
    class: Vec<u32>,
    next_class: Vec<u32>,
    class_rep: Vec<u32>,
    class_new: Vec<u32>,
    sig: Vec<u32>,
    keyed: Vec<(u64, u32)>,
    vl: Vl,
}

const NONE: u32 = u32::MAX;

/// Breadth-first search from `start`; leaves the discovery order in `scratch.order` and the
/// discovery index in `scratch.map`. Returns the number of reachable states.
fn bfs(
    n: usize,
    k: usize,
    start: usize,
    next: &impl Fn(usize, usize) -> usize,
    s: &mut Scratch,
) -> usize {
    s.map.clear();
    s.map.resize(n, NONE);
    s.order.clear();
    s.order.push(start as u32);
    s.map[start] = 0;
    let mut head = 0;
    while head < s.order.len() {
        let q = s.order[head] as usize;
        head += 1;
        for a in 0..k {
            let t = next(q, a);
            if s.map[t] == NONE {
                s.map[t] = s.order.len() as u32;
                s.order.push(t as u32);
            }
        }
    }
    s.order.len()
}

/// Prunes unreachable states and numbers the rest canonically, merging nothing.
///
/// Returns the number of states `m`; `scratch.rep[..m]` and `scratch.map` hold the result.
pub fn renumber(
    n: usize,
    k: usize,
    start: usize,
    next: impl Fn(usize, usize) -> usize,
    s: &mut Scratch,
) -> usize {
    let m = bfs(n, k, start, &next, s);
    s.rep.clear();
    s.rep.extend_from_slice(&s.order);
    m
}

/// Minimises the DFA reachable from `start` and numbers the classes canonically.
///
/// Returns the number of states `m` of the minimal DFA; `scratch.rep[..m]` and `scratch.map`
/// hold the result. Moore's refinement runs up to [`MOORE_MAX_STATES`] reachable states,
/// Valmari–Lehtinen's above (module docs); both give the same result.
pub fn canonical(
    n: usize,
    k: usize,
    start: usize,
    next: impl Fn(usize, usize) -> usize,
    accepting: impl Fn(usize) -> bool,
    s: &mut Scratch,
) -> usize {
    canonical_with(n, k, start, next, accepting, s, &mut never())
        .expect("never() does not interrupt")
}

/// [`canonical`] with an [`Interrupt`] asked every so often during long refinements.
///
/// # Errors
/// [`Error::Interrupted`] when `interrupt` returns `true`; `scratch` is then left in an
/// unspecified state.
pub fn canonical_with(
    n: usize,
    k: usize,
    start: usize,
    next: impl Fn(usize, usize) -> usize,
    accepting: impl Fn(usize) -> bool,
    s: &mut Scratch,
    interrupt: Interrupt<'_>,
) -> Result<usize> {
    canonical_by(Algorithm::Auto, n, k, start, next, accepting, s, interrupt)
}

/// Which refinement [`canonical_by`] runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Algorithm {
    /// Moore's up to [`MOORE_MAX_STATES`] reachable states, else Valmari–Lehtinen's (what
    /// [`canonical`] does).
    Auto,
    /// Moore's only, whatever the size: the test oracle (quadratic on long chains).
    Moore,
    /// Valmari–Lehtinen's only, whatever the size.
    ValmariLehtinen,
}

/// [`canonical_with`] with the refinement chosen by the caller (tests and benchmarks).
///
/// # Errors
/// [`Error::Interrupted`] when `interrupt` returns `true`.
#[allow(clippy::too_many_arguments)]
pub fn canonical_by(
    algorithm: Algorithm,
    n: usize,
    k: usize,
    start: usize,
    next: impl Fn(usize, usize) -> usize,
    accepting: impl Fn(usize) -> bool,
    s: &mut Scratch,
    interrupt: Interrupt<'_>,
) -> Result<usize> {
    let r = bfs(n, k, start, &next, s);
    let n_classes = match algorithm {
        Algorithm::Moore => moore(n, k, r, &next, &accepting, s, None).0,
        Algorithm::Auto if r <= MOORE_MAX_STATES => moore(n, k, r, &next, &accepting, s, None).0,
        Algorithm::Auto => {
            // Moore's rounds are cheap and sequential; they stop when a round gains less than
            // 1/16 of the states (a chain gains one class per round). Valmari–Lehtinen's
            // refinement then goes on from the partition reached.
            let (c, stable) = moore(n, k, r, &next, &accepting, s, Some((r / 16).max(1)));
            if stable {
                c
            } else {
                valmari_lehtinen(k, r, c, &next, s, interrupt)?
            }
        }
        Algorithm::ValmariLehtinen => {
            let c = moore(n, k, r, &next, &accepting, s, Some(usize::MAX)).0;
            valmari_lehtinen(k, r, c, &next, s, interrupt)?
        }
    };
    let m = if n_classes == r {
        // Every reachable state is its own class: the quotient is the reachable DFA, and the
        // breadth-first search of `bfs` already numbered it canonically (`map`).
        bfs_numbering(r, s)
    } else {
        number_classes(k, start, n_classes, &next, s)
    };
    Ok(m)
}

/// Moore's refinement of the `r` reachable states in `s.order`: leaves each state's class in
/// `s.class` (ids dense, `0..n_classes`) and returns `(n_classes, stable)`. Each round sorts the
/// states by their signature `(class, class of each successor)`, `O(n k log n)`; at most `n`
/// rounds. With `stall = Some(g)` it stops early (`stable = false`) after a round that gains
/// fewer than `g` classes; the partition is then coarser than the final one.
fn moore(
    n: usize,
    k: usize,
    r: usize,
    next: &impl Fn(usize, usize) -> usize,
    accepting: &impl Fn(usize) -> bool,
    s: &mut Scratch,
    stall: Option<usize>,
) -> (usize, bool) {
    s.class.clear();
    s.class.resize(n, 0);
    s.next_class.clear();
    s.next_class.resize(n, 0);
    let mut n_classes = 0;
    {
        let (mut has0, mut has1) = (false, false);
        for &q in &s.order {
            let acc = accepting(q as usize);
            s.class[q as usize] = u32::from(acc);
            has0 |= !acc;
            has1 |= acc;
        }
        if has0 && has1 {
            n_classes = 2;
        } else {
            n_classes += 1;
            if has1 {
                // Keep class ids dense: one class, id 0.
                for &q in &s.order {
                    s.class[q as usize] = 0;
                }
            }
        }
    }
    // `order` is reused as the sort buffer from here on. Each round writes every state's
    // signature (its class, then its successors' classes) once, then sorts by it: comparing
    // slices is much cheaper than re-reading the table inside the comparator.
    let w = k + 1;
    let hashed = r > MOORE_MAX_STATES;
    while n_classes < r {
        if stall == Some(usize::MAX) {
            return (n_classes, false);
        }
        let count = if hashed {
            hashed_round(n, k, r, next, s)
        } else {
            s.sig.clear();
            s.sig.resize(n * w, 0);
            for &q in &s.order {
                let q = q as usize;
                let row = &mut s.sig[q * w..(q + 1) * w];
                row[0] = s.class[q];
                for a in 0..k {
                    row[1 + a] = s.class[next(q, a)];
                }
            }
            let sig = &s.sig;
            let key = |q: u32| &sig[q as usize * w..(q as usize + 1) * w];
            s.order.sort_unstable_by(|&x, &y| key(x).cmp(key(y)));
            let mut count = 0u32;
            for i in 0..r {
                let q = s.order[i];
                if i > 0 && key(s.order[i - 1]) != key(q) {
                    count += 1;
                }
                s.next_class[q as usize] = count;
            }
            count
        };
        let refined = count as usize + 1;
        std::mem::swap(&mut s.class, &mut s.next_class);
        if refined == n_classes {
            break;
        }
        let gained = refined - n_classes;
        // A round that neither doubles the classes nor gains `g` of them: refinement is slow.
        if stall.is_some_and(|g| gained < g.min(n_classes)) && refined < r {
            return (refined, false);
        }
        n_classes = refined;
    }
    (n_classes, true)
}

/// One round of Moore's refinement for large DFAs. States are grouped by a hash of their
/// signature (sorted by the hash alone, so the sort never reads the table), then every state is
/// checked against its group's first state, in id order: the table is read sequentially and
/// the few group representatives stay in cache. Only if some group holds two signatures (a
/// hash collision) does the round sort by the signatures themselves. Writes `s.next_class`,
/// leaves the reachable states in `s.order` (in some order) and returns the largest new class
/// id.
fn hashed_round(
    n: usize,
    k: usize,
    r: usize,
    next: &impl Fn(usize, usize) -> usize,
    s: &mut Scratch,
) -> u32 {
    hashed_round_with(n, k, r, next, s, |class, q| {
        let mut h = u64::from(class[q]).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        for a in 0..k {
            h = (h.rotate_left(5) ^ u64::from(class[next(q, a)]))
                .wrapping_mul(0x517c_c1b7_2722_0a95);
        }
        h
    })
}

/// [`hashed_round`] with the signature hash `hash(class, q)` given (tests pass a colliding one).
fn hashed_round_with(
    n: usize,
    k: usize,
    r: usize,
    next: &impl Fn(usize, usize) -> usize,
    s: &mut Scratch,
    hash: impl Fn(&[u32], usize) -> u64,
) -> u32 {
    let class = &s.class;
    let sig_cmp = |x: u32, y: u32| {
        let (x, y) = (x as usize, y as usize);
        class[x].cmp(&class[y]).then_with(|| {
            (0..k)
                .map(|a| class[next(x, a)].cmp(&class[next(y, a)]))
                .find(|o| o.is_ne())
                .unwrap_or(std::cmp::Ordering::Equal)
        })
    };
    s.keyed.clear();
    for q in 0..n {
        if s.map[q] != NONE {
            s.keyed.push((hash(class, q), q as u32)); // reachable
        }
    }
    debug_assert_eq!(s.keyed.len(), r);
    s.keyed.sort_unstable_by_key(|x| x.0);
    // Group `g` is a run of equal hashes; `class_rep[g]` its first state.
    s.class_rep.clear();
    for i in 0..r {
        let (h, q) = s.keyed[i];
        if i == 0 || s.keyed[i - 1].0 != h {
            s.class_rep.push(q);
        }
        s.next_class[q as usize] = (s.class_rep.len() - 1) as u32;
        s.order[i] = q;
    }
    let reps = &s.class_rep;
    let next_class = &s.next_class;
    let collided = (0..n).any(|q| {
        s.map[q] != NONE && {
            let q0 = reps[next_class[q] as usize];
            q0 != q as u32 && sig_cmp(q0, q as u32).is_ne()
        }
    });
    if !collided {
        return (s.class_rep.len() - 1) as u32;
    }
    // Rare: sort by hash, then signature, so that equal signatures are adjacent.
    s.keyed
        .sort_unstable_by(|x, y| x.0.cmp(&y.0).then_with(|| sig_cmp(x.1, y.1)));
    let mut count = 0u32;
    for i in 0..r {
        let (h, q) = s.keyed[i];
        if i > 0 {
            let (h0, q0) = s.keyed[i - 1];
            if h0 != h || sig_cmp(q0, q).is_ne() {
                count += 1;
            }
        }
        s.next_class[q as usize] = count;
        s.order[i] = q;
    }
    count
}

/// A refinable partition of `0..len` (Valmari and Lehtinen 2008, §3): the elements of set `x`
/// are `elems[first[x]..past[x]]`, `loc[e]` is the position of `e` in `elems`, `set[e]` its set.
#[derive(Debug, Default, Clone)]
struct Partition {
    n_sets: usize,
    elems: Vec<u32>,
    loc: Vec<u32>,
    set: Vec<u32>,
    first: Vec<u32>,
    past: Vec<u32>,
}

impl Partition {
    /// One set holding `0..len` (no set if `len` is 0).
    fn init(&mut self, len: usize) {
        fill_iota(&mut self.elems, len);
        fill_iota(&mut self.loc, len);
        self.set.clear();
        self.set.resize(len, 0);
        self.first.clear();
        self.first.resize(len.max(1), 0);
        self.past.clear();
        self.past.resize(len.max(1), 0);
        self.n_sets = usize::from(len > 0);
        self.past[0] = len as u32;
    }

    /// Moves `e` to the marked front of its set; `touched` collects sets marked first now.
    #[inline]
    fn mark(&mut self, e: u32, marked: &mut [u32], touched: &mut Vec<u32>) {
        let x = self.set[e as usize] as usize;
        let i = self.loc[e as usize] as usize;
        let j = (self.first[x] + marked[x]) as usize;
        let other = self.elems[j];
        self.elems[i] = other;
        self.loc[other as usize] = i as u32;
        self.elems[j] = e;
        self.loc[e as usize] = j as u32;
        if marked[x] == 0 {
            touched.push(x as u32);
        }
        marked[x] += 1;
    }

    /// Splits every touched set into its marked and unmarked parts; the smaller part becomes a
    /// new set (what makes the refinement `O(m log n)`).
    fn split(&mut self, marked: &mut [u32], touched: &mut Vec<u32>) {
        while let Some(x) = touched.pop() {
            let x = x as usize;
            let j = self.first[x] + marked[x];
            if j == self.past[x] {
                marked[x] = 0;
                continue;
            }
            let z = self.n_sets;
            if marked[x] <= self.past[x] - j {
                self.first[z] = self.first[x];
                self.past[z] = j;
                self.first[x] = j;
            } else {
                self.past[z] = self.past[x];
                self.first[z] = j;
                self.past[x] = j;
            }
            for i in self.first[z]..self.past[z] {
                self.set[self.elems[i as usize] as usize] = z as u32;
            }
            marked[x] = 0;
            marked[z] = 0;
            self.n_sets += 1;
        }
    }
}

fn fill_iota(v: &mut Vec<u32>, len: usize) {
    v.clear();
    v.extend(0..len as u32);
}

/// Buffers of [`valmari_lehtinen`].
#[derive(Debug, Default, Clone)]
struct Vl {
    blocks: Partition,
    cords: Partition,
    /// `head[e]`: the (dense) target of transition `e = i * k + a`.
    head: Vec<u32>,
    /// Transitions into each state: `into[into_first[q]..into_first[q + 1]]`.
    into: Vec<u32>,
    into_first: Vec<u32>,
    marked: Vec<u32>,
    touched: Vec<u32>,
}

/// Valmari and Lehtinen's refinement ("Efficient minimization of DFAs with partial transition
/// functions", STACS 2008) of the `r` reachable states in `s.order`, restricted to total DFAs
/// (so no state is pruned: the dead state is a class like any other), starting from the
/// `n_start` classes in `s.class` (any partition that the final one refines and that separates
/// accepting from rejecting states). States are renamed by their position in `s.order`; transition
/// `e = i * k + a` leaves the `i`-th state of `s.order` on token `a`. Leaves each state's class in `s.class` and
/// returns the number of classes. `O(r k log r)` time.
fn valmari_lehtinen(
    k: usize,
    r: usize,
    n_start: usize,
    next: &impl Fn(usize, usize) -> usize,
    s: &mut Scratch,
    interrupt: Interrupt<'_>,
) -> Result<usize> {
    let m = r * k;
    // Dense ids: positions in `order` (which Moore's rounds may have sorted). They live in
    // `class_new`, free until the classes are numbered, so that `map` keeps the BFS indices.
    let dense = &mut s.class_new;
    dense.clear();
    dense.resize(s.map.len(), NONE);
    for (i, &q) in s.order.iter().enumerate() {
        dense[q as usize] = i as u32;
    }
    let vl = &mut s.vl;
    vl.head.clear();
    vl.head.reserve(m);
    for &q in &s.order {
        for a in 0..k {
            vl.head.push(dense[next(q as usize, a)]);
        }
    }
    // Incoming transitions of each state, by counting sort on the heads.
    vl.into_first.clear();
    vl.into_first.resize(r + 1, 0);
    for &h in &vl.head {
        vl.into_first[h as usize + 1] += 1;
    }
    for q in 0..r {
        vl.into_first[q + 1] += vl.into_first[q];
    }
    vl.into.clear();
    vl.into.resize(m, 0);
    vl.touched.clear();
    vl.marked.clear();
    vl.marked.resize(m.max(r) + 1, 0);
    {
        let fill = &mut vl.marked[..r]; // reused as the write cursor of each state
        fill.copy_from_slice(&vl.into_first[..r]);
        for (e, &h) in vl.head.iter().enumerate() {
            let c = &mut fill[h as usize];
            vl.into[*c as usize] = e as u32;
            *c += 1;
        }
        fill.fill(0);
    }
    // Blocks: the starting classes, by counting sort of the states on their class.
    let blocks = &mut vl.blocks;
    blocks.init(r);
    blocks.first.resize(r + 1, 0);
    blocks.first[..=n_start].fill(0);
    for &q in &s.order {
        blocks.first[s.class[q as usize] as usize + 1] += 1;
    }
    for c in 0..n_start {
        blocks.first[c + 1] += blocks.first[c];
    }
    blocks.past[..n_start].copy_from_slice(&blocks.first[1..=n_start]);
    {
        let fill = &mut vl.marked[..n_start]; // reused as the write cursor of each class
        fill.copy_from_slice(&blocks.first[..n_start]);
        for (i, &q) in s.order.iter().enumerate() {
            let c = s.class[q as usize] as usize;
            let pos = fill[c] as usize;
            blocks.elems[pos] = i as u32;
            blocks.loc[i] = pos as u32;
            blocks.set[i] = c as u32;
            fill[c] += 1;
        }
        fill.fill(0);
    }
    blocks.n_sets = n_start;
    // Cords: transitions grouped by token (all of token 0, then token 1, ...).
    let cords = &mut vl.cords;
    cords.init(m);
    if m > 0 {
        let mut pos = 0usize;
        for a in 0..k {
            cords.first[a] = pos as u32;
            for i in 0..r {
                let e = (i * k + a) as u32;
                cords.elems[pos] = e;
                cords.loc[e as usize] = pos as u32;
                cords.set[e as usize] = a as u32;
                pos += 1;
            }
            cords.past[a] = pos as u32;
        }
        cords.n_sets = k;
    }
    // Alternate: split blocks by each cord's sources, then cords by each block's incoming
    // transitions. Block 0 never splits anything: the starting partition is stable with respect
    // to all states, so all blocks but one suffice, and one half of every later split (Hopcroft).
    let (mut b, mut c) = (1usize, 0usize);
    let mut steps = 0usize;
    while c < vl.cords.n_sets {
        for i in vl.cords.first[c]..vl.cords.past[c] {
            let e = vl.cords.elems[i as usize] as usize;
            vl.blocks
                .mark((e / k) as u32, &mut vl.marked, &mut vl.touched);
        }
        vl.blocks.split(&mut vl.marked, &mut vl.touched);
        steps += (vl.cords.past[c] - vl.cords.first[c]) as usize;
        c += 1;
        while b < vl.blocks.n_sets {
            for i in vl.blocks.first[b]..vl.blocks.past[b] {
                let q = vl.blocks.elems[i as usize] as usize;
                for j in vl.into_first[q]..vl.into_first[q + 1] {
                    let e = vl.into[j as usize];
                    vl.cords.mark(e, &mut vl.marked, &mut vl.touched);
                    steps += 1;
                }
            }
            vl.cords.split(&mut vl.marked, &mut vl.touched);
            b += 1;
        }
        if steps >= INTERRUPT_EVERY {
            steps = 0;
            if interrupt() {
                return Err(Error::Interrupted);
            }
        }
    }
    // Blocks are indexed by BFS index; classes by state id, as Moore leaves them.
    let n_classes = vl.blocks.n_sets.max(1);
    s.class.clear();
    s.class.resize(s.map.len(), 0);
    for (i, &q) in s.order.iter().enumerate() {
        s.class[q as usize] = vl.blocks.set[i];
    }
    Ok(n_classes)
}

/// The canonical numbering of a DFA whose `r` reachable states are pairwise inequivalent: the
/// discovery order of [`bfs`], whose indices `s.map` still holds; fills `s.rep` and returns `r`.
fn bfs_numbering(r: usize, s: &mut Scratch) -> usize {
    s.rep.clear();
    s.rep.resize(r, 0);
    for (q, &j) in s.map.iter().enumerate() {
        if j != NONE {
            s.rep[j as usize] = q as u32;
        }
    }
    r
}

/// Numbers the classes left in `s.class` by a breadth-first search over the quotient from the
/// start's class, tokens in order; fills `s.rep` and `s.map` and returns the number of classes.
fn number_classes(
    k: usize,
    start: usize,
    n_classes: usize,
    next: &impl Fn(usize, usize) -> usize,
    s: &mut Scratch,
) -> usize {
    // Number the classes by a breadth-first search over the quotient.
    s.class_rep.clear();
    s.class_rep.resize(n_classes, NONE);
    for &q in &s.order {
        let c = s.class[q as usize] as usize;
        if s.class_rep[c] == NONE {
            s.class_rep[c] = q;
        }
    }
    s.class_new.clear();
    s.class_new.resize(n_classes, NONE);
    s.rep.clear();
    let c0 = s.class[start] as usize;
    s.class_new[c0] = 0;
    s.rep.push(s.class_rep[c0]);
    let mut head = 0;
    while head < s.rep.len() {
        let q = s.rep[head] as usize;
        head += 1;
        for a in 0..k {
            let c = s.class[next(q, a)] as usize;
            if s.class_new[c] == NONE {
                s.class_new[c] = s.rep.len() as u32;
                s.rep.push(s.class_rep[c]);
            }
        }
    }
    // Every state reachable from `start` falls in a class reachable in the quotient.
    for &q in &s.order {
        s.map[q as usize] = s.class_new[s.class[q as usize] as usize];
    }
    s.rep.len()
}

#[cfg(test)]
mod tests {
    use super::super::Dfa;

    #[test]
    fn canonical_merges_equivalent_states() {
        // States 1 and 2 both accept after one more token; 3 is the accepting sink.
        let d = Dfa::new(1, vec![1, 2, 3, 3], vec![false, false, false, true], 0).unwrap();
        let m = d.minimize();
        assert_eq!(m.n_states(), 4);
        let d = Dfa::new(
            2,
            vec![1, 2, 3, 3, 3, 3, 3, 3],
            vec![false, false, false, true],
            0,
        )
        .unwrap();
        let m = d.minimize();
        assert_eq!(m.n_states(), 3);
        assert_eq!(m.transitions(), &[1, 1, 2, 2, 2, 2]);
        assert_eq!(m.accepting(), &[false, false, true]);
    }

    #[test]
    fn canonical_of_empty_language_is_one_rejecting_state() {
        let d = Dfa::new(2, vec![1, 0, 1, 1], vec![false, false], 0).unwrap();
        assert_eq!(d.minimize(), Dfa::trivial(2, false));
        let d = Dfa::new(1, vec![1, 1], vec![true, true], 0).unwrap();
        assert_eq!(d.minimize(), Dfa::trivial(1, true));
    }

    #[test]
    fn hash_collisions_do_not_merge_classes() {
        // A random DFA whose reachable states get classes from one hashed round with the real
        // hash and with hashes that collide all the time: the partitions must be the same.
        let (n, k) = (300usize, 3usize);
        let mut x = 7u64;
        let t: Vec<u32> = (0..n * k)
            .map(|_| {
                x = crate::rng::mix64(x);
                (x % n as u64) as u32
            })
            .collect();
        let next = |q: usize, a: usize| t[q * k + a] as usize;
        let partition = |hash: &dyn Fn(&[u32], usize) -> u64| {
            let mut s = super::Scratch::default();
            let r = super::bfs(n, k, 0, &next, &mut s);
            s.class = (0..n as u32).map(|q| q % 3).collect();
            s.next_class = vec![0; n];
            let c = super::hashed_round_with(n, k, r, &next, &mut s, hash);
            let ids: Vec<u32> = (0..n)
                .filter(|&q| s.map[q] != super::NONE)
                .collect::<Vec<_>>()
                .iter()
                .map(|&q| s.next_class[q])
                .collect();
            (c, ids)
        };
        let real = partition(&|class, q| {
            let mut h = u64::from(class[q]);
            for a in 0..k {
                h = h.wrapping_mul(1_000_003) ^ u64::from(class[next(q, a)]);
            }
            h
        });
        for weak in [
            &(|_: &[u32], _: usize| 0u64) as &dyn Fn(&[u32], usize) -> u64,
            &|c, q| u64::from(c[q] % 2),
        ] {
            let got = partition(weak);
            assert_eq!(got.0, real.0, "same number of classes");
            // Same partition: class ids correspond one to one.
            let mut to = std::collections::HashMap::new();
            for (a, b) in real.1.iter().zip(&got.1) {
                assert_eq!(*to.entry(*a).or_insert(*b), *b);
            }
        }
    }

    #[test]
    fn renumber_prunes_and_orders_by_bfs() {
        // Start at 2: 2 -> {0 on a, 2 on b}; 0 -> 0; state 1 unreachable.
        let d = Dfa::new(2, vec![0, 0, 1, 1, 0, 2], vec![true, false, false], 2).unwrap();
        let mut out = Dfa::placeholder(2);
        d.renumber_into(2, &mut super::Scratch::default(), &mut out);
        assert_eq!(out.transitions(), &[1, 0, 1, 1]);
        assert_eq!(out.accepting(), &[false, true]);
    }
}
