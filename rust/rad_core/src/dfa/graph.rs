//! Graph featurisation of DFAs for the encoder (paper §3.3, dfax `to_graph`).
//!
//! A DFA of `S` state slots becomes a dense graph with one node per state:
//! - `node_features: [S, 4]` `f32`, columns `[initial, accepting, rejecting, other]`, all zero on
//!   padding states (a rejecting state is a non-accepting sink);
//! - `edge_tokens: [S, S, K]` `f32`, `edge_tokens[p, q, a] = 1` iff token `a` leads from `p` to `q`:
//!   one edge per (source, target) pair with a multi-hot token vector;
//! - `edge_mask: [S, S]` `bool`, true where an edge exists.
//!
//! A conjunction of several DFAs (paper Remark 3.3) is one graph: an AND node (index 0, with a
//! fifth feature column set) with an edge to each DFA's initial state, followed by the DFAs'
//! states; no product is built.

use super::batch::{validate_rows, Shape};
use crate::error::{Error, Result};

/// The largest `max_nodes` of a conjunction graph. Each graph holds `max_nodes² × K` edge
/// floats, so larger graphs could not be stored anyway.
pub const MAX_GRAPH_NODES: usize = 1 << 16;

/// Width of a plain DFA's node features.
pub const NODE_FEATURES: usize = 4;
/// Width of node features in a conjunction graph (the extra column marks the AND node).
pub const CONJ_NODE_FEATURES: usize = 5;

/// The lengths of [`featurize`]'s three outputs for `shape`: `[B*S*4, B*S*S*K, B*S*S]`.
///
/// # Errors
/// [`Error::Invalid`] when a length overflows.
pub fn feature_sizes(shape: Shape) -> Result<[usize; 3]> {
    let (b, s, k) = (shape.batch, shape.max_states, shape.n_tokens);
    Ok([
        crate::mem::len_of("node_features", &[b, s, NODE_FEATURES])?,
        crate::mem::len_of("edge_tokens", &[b, s, s, k])?,
        crate::mem::len_of("edge_mask", &[b, s, s])?,
    ])
}

/// The lengths of [`featurize_conjunctions`]'s four outputs: `[G*N*5, G*N*N*K, G*N*N, G]`.
///
/// # Errors
/// [`Error::Invalid`] if `n_groups` exceeds the batch size (every conjunction needs a DFA),
/// `max_nodes` is 0 or above [`MAX_GRAPH_NODES`], or a length overflows.
pub fn conjunction_sizes(shape: Shape, n_groups: usize, max_nodes: usize) -> Result<[usize; 4]> {
    if n_groups > shape.batch {
        return Err(Error::invalid(
            "n_groups",
            format!(
                "{n_groups} conjunctions need at least one DFA each; the batch has {}",
                shape.batch
            ),
        ));
    }
    if !(1..=MAX_GRAPH_NODES).contains(&max_nodes) {
        return Err(Error::invalid(
            "max_nodes",
            format!("must be in 1..={MAX_GRAPH_NODES}, got {max_nodes}"),
        ));
    }
    let (g, nn, k) = (n_groups, max_nodes, shape.n_tokens);
    Ok([
        crate::mem::len_of("node_features", &[g, nn, CONJ_NODE_FEATURES])?,
        crate::mem::len_of("edge_tokens", &[g, nn, nn, k])?,
        crate::mem::len_of("edge_mask", &[g, nn, nn])?,
        g,
    ])
}

/// Writes the features of the batch's rows, rows in canonical form (start 0).
///
/// `node_features: [B*S*4]`, `edge_tokens: [B*S*S*K]`, `edge_mask: [B*S*S]`; all overwritten.
///
/// # Errors
/// [`Error::Invalid`] if a buffer has the wrong length.
pub fn featurize(
    shape: Shape,
    transitions: &[u8],
    accepting: &[bool],
    n_states: &[i64],
    node_features: &mut [f32],
    edge_tokens: &mut [f32],
    edge_mask: &mut [bool],
) -> Result<()> {
    let (b, s, k) = (shape.batch, shape.max_states, shape.n_tokens);
    let [nf, et, em] = feature_sizes(shape)?;
    check_len("node_features", node_features.len(), nf)?;
    check_len("edge_tokens", edge_tokens.len(), et)?;
    check_len("edge_mask", edge_mask.len(), em)?;
    check_len("transitions", transitions.len(), b * s * k)?;
    check_len("accepting", accepting.len(), b * s)?;
    check_len("n_states", n_states.len(), b)?;
    validate_rows(shape, transitions, n_states)?;
    node_features.fill(0.0);
    edge_tokens.fill(0.0);
    edge_mask.fill(false);
    for r in 0..b {
        let n = n_states[r] as usize;
        let t = &transitions[r * s * k..(r + 1) * s * k];
        let acc = &accepting[r * s..(r + 1) * s];
        write_dfa(
            t,
            acc,
            n,
            k,
            0,
            s,
            NODE_FEATURES,
            &mut node_features[r * s * NODE_FEATURES..(r + 1) * s * NODE_FEATURES],
            &mut edge_tokens[r * s * s * k..(r + 1) * s * s * k],
            &mut edge_mask[r * s * s..(r + 1) * s * s],
        );
    }
    Ok(())
}

fn check_len(arg: &'static str, got: usize, want: usize) -> Result<()> {
    if got == want {
        Ok(())
    } else {
        Err(Error::invalid(
            arg,
            format!("expected {want} entries, got {got}"),
        ))
    }
}

/// Writes one DFA's `n` states at node offset `off` of a graph with `nodes` node slots.
#[allow(clippy::too_many_arguments)]
fn write_dfa(
    t: &[u8],
    acc: &[bool],
    n: usize,
    k: usize,
    off: usize,
    nodes: usize,
    width: usize,
    node_features: &mut [f32],
    edge_tokens: &mut [f32],
    edge_mask: &mut [bool],
) {
    for q in 0..n {
        let row = &t[q * k..(q + 1) * k];
        let accept = acc[q];
        let reject = !accept && row.iter().all(|&x| x as usize == q);
        let f = &mut node_features[(off + q) * width..(off + q + 1) * width];
        f[0] = f32::from(u8::from(q == 0));
        f[1] = f32::from(u8::from(accept));
        f[2] = f32::from(u8::from(reject));
        f[3] = f32::from(u8::from(!accept && !reject));
        for (a, &x) in row.iter().enumerate() {
            let (p, dst) = (off + q, off + x as usize);
            edge_tokens[(p * nodes + dst) * k + a] = 1.0;
            edge_mask[p * nodes + dst] = true;
        }
    }
}

/// Featurises `n_groups` conjunctions: DFA `r` of the batch belongs to conjunction `group[r]`.
///
/// Graph `g` has `max_nodes` slots: node 0 is its AND node, then the states of its DFAs in
/// batch order. `node_features: [G*N*5]`, `edge_tokens: [G*N*N*K]`, `edge_mask: [G*N*N]`,
/// `n_nodes: [G]`.
///
/// # Errors
/// [`Error::Invalid`] if a group index is out of range, a group is empty or needs more than
/// `max_nodes` nodes, a bound of [`conjunction_sizes`] is broken, or a buffer has the wrong
/// length.
#[allow(clippy::too_many_arguments)]
pub fn featurize_conjunctions(
    shape: Shape,
    transitions: &[u8],
    accepting: &[bool],
    n_states: &[i64],
    group: &[i64],
    n_groups: usize,
    max_nodes: usize,
    node_features: &mut [f32],
    edge_tokens: &mut [f32],
    edge_mask: &mut [bool],
    n_nodes: &mut [i64],
) -> Result<()> {
    let (b, s, k) = (shape.batch, shape.max_states, shape.n_tokens);
    let nn = max_nodes;
    check_len("group", group.len(), b)?;
    check_len("transitions", transitions.len(), b * s * k)?;
    check_len("accepting", accepting.len(), b * s)?;
    check_len("n_states", n_states.len(), b)?;
    validate_rows(shape, transitions, n_states)?;
    let [nf, et, em, gs] = conjunction_sizes(shape, n_groups, max_nodes)?;
    check_len("node_features", node_features.len(), nf)?;
    check_len("edge_tokens", edge_tokens.len(), et)?;
    check_len("edge_mask", edge_mask.len(), em)?;
    check_len("n_nodes", n_nodes.len(), gs)?;
    n_nodes.fill(1);
    for (r, &g) in group.iter().enumerate() {
        if g < 0 || g as usize >= n_groups {
            return Err(Error::invalid(
                "group",
                format!("entry {r} is {g}, outside 0..{n_groups}"),
            ));
        }
        n_nodes[g as usize] += n_states[r];
    }
    if let Some(g) = n_nodes.iter().position(|&n| n == 1) {
        return Err(Error::invalid(
            "group",
            format!("conjunction {g} has no DFA"),
        ));
    }
    if let Some(g) = n_nodes.iter().position(|&n| n as usize > nn) {
        return Err(Error::invalid(
            "max_nodes",
            format!(
                "conjunction {g} needs {} nodes, more than max_nodes = {nn}",
                n_nodes[g]
            ),
        ));
    }
    node_features.fill(0.0);
    edge_tokens.fill(0.0);
    edge_mask.fill(false);
    let w = CONJ_NODE_FEATURES;
    let mut next_free = vec![1usize; n_groups];
    for g in 0..n_groups {
        node_features[g * nn * w + 4] = 1.0;
    }
    for (r, &g) in group.iter().enumerate() {
        let g = g as usize;
        let n = n_states[r] as usize;
        let off = next_free[g];
        next_free[g] += n;
        edge_mask[g * nn * nn + off] = true; // AND -> this DFA's initial state
        write_dfa(
            &transitions[r * s * k..(r + 1) * s * k],
            &accepting[r * s..(r + 1) * s],
            n,
            k,
            off,
            nn,
            w,
            &mut node_features[g * nn * w..(g + 1) * nn * w],
            &mut edge_tokens[g * nn * nn * k..(g + 1) * nn * nn * k],
            &mut edge_mask[g * nn * nn..(g + 1) * nn * nn],
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn featurize_reach_dfa() {
        // 0 --a--> 1 (accepting sink); b stays; capacity 3.
        let shape = Shape {
            batch: 1,
            max_states: 3,
            n_tokens: 2,
        };
        let t = [1u8, 0, 1, 1, 2, 2];
        let acc = [false, true, false];
        let (mut nf, mut et, mut em) = (vec![0.0; 12], vec![0.0; 18], vec![false; 9]);
        featurize(shape, &t, &acc, &[2], &mut nf, &mut et, &mut em).unwrap();
        assert_eq!(nf, [1., 0., 0., 1., 0., 1., 0., 0., 0., 0., 0., 0.]);
        assert_eq!(&et[..4], &[0., 1., 1., 0.]); // (0,0): b; (0,1): a
        assert_eq!(
            em,
            [true, true, false, false, true, false, false, false, false]
        );
    }
}
