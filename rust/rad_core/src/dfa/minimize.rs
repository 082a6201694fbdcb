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

/// Minimises the DFA reachable from `start` (Moore's partition refinement) and numbers the
/// classes canonically.
///
/// Returns the number of states `m` of the minimal DFA; `scratch.rep[..m]` and `scratch.map`
/// hold the result. Each refinement round sorts the reachable states by their signature
/// `(class, class of each successor)`, which costs `O(n k log n)`; there are at most `n` rounds.
pub fn canonical(
    n: usize,
    k: usize,
    start: usize,
    next: impl Fn(usize, usize) -> usize,
    accepting: impl Fn(usize) -> bool,
    s: &mut Scratch,
) -> usize {
    let r = bfs(n, k, start, &next, s);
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
    while n_classes < r {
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
        let refined = count as usize + 1;
        std::mem::swap(&mut s.class, &mut s.next_class);
        if refined == n_classes {
            break;
        }
        n_classes = refined;
    }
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
    fn renumber_prunes_and_orders_by_bfs() {
        // Start at 2: 2 -> {0 on a, 2 on b}; 0 -> 0; state 1 unreachable.
        let d = Dfa::new(2, vec![0, 0, 1, 1, 0, 2], vec![true, false, false], 2).unwrap();
        let mut out = Dfa::placeholder(2);
        d.renumber_into(2, &mut super::Scratch::default(), &mut out);
        assert_eq!(out.transitions(), &[1, 0, 1, 1]);
        assert_eq!(out.accepting(), &[false, true]);
    }
}
