//! Inference of the RAD encoder: the GATv2 DFA encoder of `rad_envs.torchrl.encoder`.
//!
//! # Overview
//! [`Encoder`] holds the weights of a trained encoder (the JAX `EncoderModule` layout) rearranged
//! for inference, and [`Encoder::embed`] maps a batch of canonical DFA rows to embeddings. It
//! computes what the torch module computes, without autograd:
//!
//! - a DFA with `n` states is a graph with one node per state (features: initial, accepting,
//!   rejecting, other) and one edge per (source, distinct target) pair with edge features
//!   `[h_src, tokens, h_tgt]`;
//! - `n` rounds (capped by `max_rounds`) of one shared GATv2 layer on `[h ‖ h0]`: each state
//!   attends over the targets of its outgoing edges, four heads summed, then `tanh`;
//! - the embedding is a linear readout of the initial state.
//!
//! An encoder with an AND node ([`Encoder::with_and_node`]'s weights) embeds conjunctions of
//! DFAs (the cDFA graph, `docs/encoder.md#the-and-node`): each conjunct runs its own rounds as
//! above, then one more round of the same layer updates an AND node whose outgoing edges lead
//! to the conjuncts' initial states, and the embedding is the linear readout of the AND node.
//! Such an encoder reads a single DFA as the conjunction of one.
//!
//! Three exact rearrangements make it fast. Every term that does not depend on `h` (the `h0`
//! half of the inputs, the edge features) is folded into per-node-type and per-token tables
//! once. A state at BFS distance `d` from the initial state only influences the embedding in the
//! first `rounds − d` rounds, so only those are computed. A non-initial sink (a state whose
//! every transition is a self-loop) evolves identically in every DFA, so its states are
//! precomputed once per weight set. DFAs are processed in chunks whose node states go through
//! one small matrix product per round; the result for a DFA does not depend on the batch it is
//! in, on its position, or on the number of threads.

// Index loops mirror the formulas (and vectorise as well as iterator chains here).
#![allow(clippy::needless_range_loop)]

pub mod train;

use rayon::prelude::*;

use crate::dfa::batch::Shape;
use crate::error::{Error, Result};

/// Node feature columns: initial, accepting, rejecting, other.
pub const NODE_FEATURES: usize = 4;
/// Number of distinct node-feature codes (4 binary columns).
const CODES: usize = 1 << NODE_FEATURES;
/// Rounds precomputed for the shared sink states (the largest DFA has 256 states).
const MAX_ROUNDS: usize = 256;
/// DFAs per chunk: their node states and edge tables stay in cache.
const CHUNK: usize = 64;
/// Code of a non-initial accepting sink and of a non-initial rejecting sink.
const SINK_CODES: [usize; 2] = [0b0010, 0b0100];

/// Dimensions of an encoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EncoderShape {
    /// Alphabet size `K` (edge features are `K + 8` wide).
    pub n_tokens: usize,
    /// Width of node states (64 in the paper: twice the embedding size).
    pub hidden: usize,
    /// Attention heads (summed).
    pub heads: usize,
    /// Embedding size (32).
    pub dim: usize,
    /// Cap on message-passing rounds (`None`: `n` rounds for an `n`-state DFA).
    pub max_rounds: Option<usize>,
}

/// The weights in the layout of the JAX `EncoderModule` (flax kernels, `[in, out]`, row-major).
#[derive(Clone, Copy, Debug)]
pub struct Weights<'a> {
    /// `linear_h`: `[4, hidden]`.
    pub linear_h: &'a [f32],
    /// `linear_e`: `[K + 8, hidden]`.
    pub linear_e: &'a [f32],
    /// `gatv2/W_a`: `[5 * hidden, heads * hidden]`, inputs `[x_src, e, x_tgt]`, `x = [h, h0]`.
    pub w_a: &'a [f32],
    /// `gatv2/W_m`: `[3 * hidden, heads * hidden]`, inputs `[e, x_tgt]`.
    pub w_m: &'a [f32],
    /// `gatv2/a`: `[hidden, 1]`.
    pub a: &'a [f32],
    /// `g_embed`: `[hidden, dim]`.
    pub g_embed: &'a [f32],
    /// The AND node's weights, `None` for an encoder of single DFAs only.
    pub and_node: Option<AndWeights<'a>>,
}

/// The two weights of the AND node, both `[hidden]`: the extra (AND) column of the node
/// features, seen by `linear_h` and by the source block of `linear_e`.
#[derive(Clone, Copy, Debug)]
pub struct AndWeights<'a> {
    /// The AND node's initial state `h0` (its `linear_h` column).
    pub h0: &'a [f32],
    /// Its term in the features of the edges that leave it (its `linear_e` source column).
    pub edge: &'a [f32],
}

/// The AND node's terms folded for inference.
#[derive(Clone, Debug)]
struct AndNode {
    /// `[CODES, F]`: the attention of the AND node on an initial state with this code, less its
    /// `h` term.
    att: Vec<f32>,
    /// `[CODES, F]`: the message of such an initial state, less its `h` term.
    msg: Vec<f32>,
}

/// A trained encoder, ready for inference.
#[derive(Clone, Debug)]
pub struct Encoder {
    shape: EncoderShape,
    /// `[hidden, 3F]`: the `h` rows of the source attention, target attention and target
    /// message maps (`F = heads * hidden`).
    w_h: Vec<f32>,
    h0: Vec<f32>,    // [CODES, hidden]
    c_src: Vec<f32>, // [CODES, F] attention terms of a source's features (+ its h0)
    c_tgt: Vec<f32>, // [CODES, F] attention terms of a target's features (+ its h0)
    t_att: Vec<f32>, // [K, F] attention term of each token on the edge
    d_src: Vec<f32>, // [CODES, F] message terms of a source's features
    d_tgt: Vec<f32>, // [CODES, F] message terms of a target's features (+ its h0)
    t_msg: Vec<f32>, // [K, F]
    a: Vec<f32>,     // [hidden]
    g: Vec<f32>,     // [hidden, dim]
    /// `[2, MAX_ROUNDS + 1, 3F]`: `W_h h` of the shared sinks after each round.
    sink_hw: Vec<f32>,
    and_node: Option<AndNode>,
}

impl Encoder {
    /// Prepares an encoder from its weights.
    ///
    /// # Errors
    /// [`Error::Invalid`] if a dimension is 0, a weight has the wrong length or a weight is
    /// not finite.
    pub fn new(shape: EncoderShape, w: Weights<'_>) -> Result<Self> {
        let EncoderShape {
            n_tokens: k,
            hidden: hid,
            heads,
            dim,
            max_rounds,
        } = shape;
        for (name, v) in [
            ("n_tokens", k),
            ("hidden", hid),
            ("heads", heads),
            ("dim", dim),
        ] {
            if v == 0 {
                return Err(Error::invalid(name, "must be positive"));
            }
        }
        if max_rounds == Some(0) {
            return Err(Error::invalid("max_rounds", "must be positive or None"));
        }
        let f = heads * hid;
        let ef = k + 2 * NODE_FEATURES;
        check("linear_h", w.linear_h.len(), NODE_FEATURES * hid)?;
        check("linear_e", w.linear_e.len(), ef * hid)?;
        check("w_a", w.w_a.len(), 5 * hid * f)?;
        check("w_m", w.w_m.len(), 3 * hid * f)?;
        check("a", w.a.len(), hid)?;
        check("g_embed", w.g_embed.len(), hid * dim)?;
        let and_weights = w.and_node.map(|n| [("and_h0", n.h0), ("and_edge", n.edge)]);
        for (name, m) in and_weights.iter().flatten() {
            check(name, m.len(), hid)?;
        }
        for (name, m) in [
            ("linear_h", w.linear_h),
            ("linear_e", w.linear_e),
            ("w_a", w.w_a),
            ("w_m", w.w_m),
            ("a", w.a),
            ("g_embed", w.g_embed),
        ]
        .into_iter()
        .chain(and_weights.into_iter().flatten())
        {
            // A NaN or infinite weight would make every embedding NaN.
            if let Some(i) = m.iter().position(|x| !x.is_finite()) {
                return Err(Error::invalid(
                    name,
                    format!("entry {i} is {}, weights must be finite", m[i]),
                ));
            }
        }
        let row = |m: &[f32], r: usize, width: usize| -> Vec<f64> {
            m[r * width..(r + 1) * width]
                .iter()
                .map(|&x| f64::from(x))
                .collect()
        };
        // v @ m[rows r0..r0+len] (f64), m with `width` columns.
        let vecmat = |v: &[f64], m: &[f32], r0: usize, width: usize| -> Vec<f64> {
            let mut out = vec![0.0; width];
            for (i, &vi) in v.iter().enumerate() {
                if vi == 0.0 {
                    continue;
                }
                for (o, &x) in out
                    .iter_mut()
                    .zip(&m[(r0 + i) * width..(r0 + i + 1) * width])
                {
                    *o += vi * f64::from(x);
                }
            }
            out
        };
        let mut w_h = vec![0f32; hid * 3 * f];
        for i in 0..hid {
            let dst = &mut w_h[i * 3 * f..(i + 1) * 3 * f];
            dst[..f].copy_from_slice(&w.w_a[i * f..(i + 1) * f]);
            dst[f..2 * f].copy_from_slice(&w.w_a[(3 * hid + i) * f..(3 * hid + i + 1) * f]);
            dst[2 * f..].copy_from_slice(&w.w_m[(hid + i) * f..(hid + i + 1) * f]);
        }
        // Edge-feature rows pushed through linear_e then the e-blocks of W_a and W_m.
        let m_att: Vec<Vec<f64>> = (0..ef)
            .map(|r| vecmat(&row(w.linear_e, r, hid), w.w_a, 2 * hid, f))
            .collect();
        let m_msg: Vec<Vec<f64>> = (0..ef)
            .map(|r| vecmat(&row(w.linear_e, r, hid), w.w_m, 0, f))
            .collect();
        // The AND node's own terms: its source features (h = h0 in its only round) and the
        // AND column of its edges' features.
        let and_own = w.and_node.map(|n| {
            let (h, e) = (to_f64(n.h0), to_f64(n.edge));
            let mut att = vecmat(&h, w.w_a, 0, f);
            add(&mut att, &vecmat(&h, w.w_a, hid, f));
            add(&mut att, &vecmat(&e, w.w_a, 2 * hid, f));
            (att, vecmat(&e, w.w_m, 0, f))
        });
        let mut and_node = and_own.as_ref().map(|_| AndNode {
            att: vec![0f32; CODES * f],
            msg: vec![0f32; CODES * f],
        });
        let mut h0 = vec![0f32; CODES * hid];
        let (mut c_src, mut c_tgt) = (vec![0f32; CODES * f], vec![0f32; CODES * f]);
        let (mut d_src, mut d_tgt) = (vec![0f32; CODES * f], vec![0f32; CODES * f]);
        for code in 0..CODES {
            let mut h = vec![0f64; hid];
            for b in 0..NODE_FEATURES {
                if code >> b & 1 == 1 {
                    for (x, y) in h.iter_mut().zip(row(w.linear_h, b, hid)) {
                        *x += y;
                    }
                }
            }
            for (dst, x) in h0[code * hid..(code + 1) * hid].iter_mut().zip(&h) {
                *dst = *x as f32;
            }
            let mut cs = vecmat(&h, w.w_a, hid, f);
            let mut ct = vecmat(&h, w.w_a, 4 * hid, f);
            let mut ds = vec![0f64; f];
            let mut dt = vecmat(&h, w.w_m, 2 * hid, f);
            for b in 0..NODE_FEATURES {
                if code >> b & 1 == 1 {
                    add(&mut cs, &m_att[b]);
                    add(&mut ct, &m_att[NODE_FEATURES + k + b]);
                    add(&mut ds, &m_msg[b]);
                    add(&mut dt, &m_msg[NODE_FEATURES + k + b]);
                }
            }
            if let (Some(node), Some((att, msg))) = (and_node.as_mut(), and_own.as_ref()) {
                let mut x = att.clone();
                add(&mut x, &ct);
                store(&mut node.att[code * f..(code + 1) * f], &x);
                let mut x = msg.clone();
                add(&mut x, &dt);
                store(&mut node.msg[code * f..(code + 1) * f], &x);
            }
            store(&mut c_src[code * f..(code + 1) * f], &cs);
            store(&mut c_tgt[code * f..(code + 1) * f], &ct);
            store(&mut d_src[code * f..(code + 1) * f], &ds);
            store(&mut d_tgt[code * f..(code + 1) * f], &dt);
        }
        let (mut t_att, mut t_msg) = (vec![0f32; k * f], vec![0f32; k * f]);
        for a in 0..k {
            store(&mut t_att[a * f..(a + 1) * f], &m_att[NODE_FEATURES + a]);
            store(&mut t_msg[a * f..(a + 1) * f], &m_msg[NODE_FEATURES + a]);
        }
        let mut enc = Self {
            shape,
            w_h,
            h0,
            c_src,
            c_tgt,
            t_att,
            d_src,
            d_tgt,
            t_msg,
            a: w.a.to_vec(),
            g: w.g_embed.to_vec(),
            sink_hw: Vec::new(),
            and_node,
        };
        enc.sink_hw = enc.sink_sequences();
        Ok(enc)
    }

    /// The encoder's dimensions.
    pub fn shape(&self) -> EncoderShape {
        self.shape
    }

    /// Whether the encoder has an AND node (it embeds conjunctions, reading each at its AND
    /// node, a single DFA as the conjunction of one).
    pub fn has_and_node(&self) -> bool {
        self.and_node.is_some()
    }

    /// `W_h h` of the two shared sinks after each round `0..=MAX_ROUNDS`.
    fn sink_sequences(&self) -> Vec<f32> {
        let (hid, f, k) = (self.shape.hidden, self.f(), self.shape.n_tokens);
        let mut out = vec![0f32; 2 * (MAX_ROUNDS + 1) * 3 * f];
        for (c, &code) in SINK_CODES.iter().enumerate() {
            // The self-loop carries every token; its softmax weight is 1.
            let mut msg = vec![0f32; f];
            for d in 0..f {
                let mut m = self.d_src[code * f + d] + self.d_tgt[code * f + d];
                for a in 0..k {
                    m += self.t_msg[a * f + d];
                }
                msg[d] = m;
            }
            let mut h = self.h0[code * hid..(code + 1) * hid].to_vec();
            for r in 0..=MAX_ROUNDS {
                let hw = &mut out[(c * (MAX_ROUNDS + 1) + r) * 3 * f..][..3 * f];
                gemm::<Plain>(&h, 1, hid, &self.w_h, 3 * f, 0..3 * f, hw);
                let mut acc = vec![0f32; hid];
                for hd in 0..self.shape.heads {
                    for d in 0..hid {
                        acc[d] += msg[hd * hid + d] + hw[2 * f + hd * hid + d];
                    }
                }
                for (x, &y) in h.iter_mut().zip(&acc) {
                    *x = tanh(y);
                }
            }
        }
        out
    }

    fn f(&self) -> usize {
        self.shape.heads * self.shape.hidden
    }

    /// Embeds `shape.batch` canonical DFA rows into `out` (`[B, dim]`, overwritten).
    ///
    /// Rows follow the `DfaBatch` layout: `transitions [B, S, K]`, `accepting [B, S]`,
    /// `n_states [B]`; row `b` uses its first `n_states[b]` states, state 0 is initial. Rows
    /// are processed in parallel (rayon); each row's result is the same whatever the batch.
    /// With an AND node, each row is read as the conjunction of one (the AND node's readout).
    ///
    /// # Errors
    /// [`Error::Invalid`] if `K` differs from the encoder's, a buffer has the wrong length, or a
    /// row has `n_states` outside `1..=S` or a transition outside `0..n_states`.
    pub fn embed(
        &self,
        shape: Shape,
        transitions: &[u8],
        accepting: &[bool],
        n_states: &[i64],
        out: &mut [f32],
    ) -> Result<()> {
        self.check_rows(shape, transitions, accepting, n_states)?;
        check("out", out.len(), shape.batch * self.shape.dim)?;
        let rows = Rows {
            s: shape.max_states,
            k: shape.n_tokens,
            transitions,
            accepting,
            n_states,
        };
        match &self.and_node {
            None => self.rows_pass(&rows, shape.batch, Readout::Embedding, out),
            Some(node) => {
                let starts: Vec<usize> = (0..=shape.batch).collect();
                self.and_pass(node, &rows, &starts, out);
            }
        }
        Ok(())
    }

    /// Embeds `n_conjuncts.len()` conjunctions into `out` (`[G, dim]`, overwritten).
    ///
    /// The layout of `CDFABatch`: `shape.batch = G * max_conjuncts` DFA rows, conjunction `g`
    /// holding rows `g * max_conjuncts ..` of which its first `n_conjuncts[g]` are its
    /// conjuncts (the other rows are not read). A conjunction with no conjunct (it accepts
    /// everything) is embedded as the conjunction of the one-state accepting DFA, its canonical
    /// equivalent. An encoder without an AND node embeds conjunctions of at most one conjunct
    /// (as that DFA).
    ///
    /// # Errors
    /// [`Error::Invalid`] as for [`Encoder::embed`], if `shape.batch` is not
    /// `G * max_conjuncts`, if an `n_conjuncts` entry is outside `0..=max_conjuncts`, or if the
    /// encoder has no AND node and a conjunction has several conjuncts.
    #[allow(clippy::too_many_arguments)]
    pub fn embed_conjunctions(
        &self,
        shape: Shape,
        max_conjuncts: usize,
        transitions: &[u8],
        accepting: &[bool],
        n_states: &[i64],
        n_conjuncts: &[i64],
        out: &mut [f32],
    ) -> Result<()> {
        let g = n_conjuncts.len();
        if max_conjuncts == 0 || Some(shape.batch) != g.checked_mul(max_conjuncts) {
            return Err(Error::invalid(
                "n_conjuncts",
                format!(
                    "{g} conjunctions of {max_conjuncts} slots need {} DFA rows, got {}",
                    g.saturating_mul(max_conjuncts),
                    shape.batch
                ),
            ));
        }
        check("out", out.len(), g * self.shape.dim)?;
        let (s, k) = (shape.max_states, shape.n_tokens);
        check("transitions", transitions.len(), shape.batch * s * k)?;
        check("accepting", accepting.len(), shape.batch * s)?;
        check("n_states", n_states.len(), shape.batch)?;
        let mut starts = Vec::with_capacity(g + 1);
        starts.push(0usize);
        for (i, &c) in n_conjuncts.iter().enumerate() {
            if c < 0 || c as usize > max_conjuncts {
                return Err(Error::invalid(
                    "n_conjuncts",
                    format!("entry {i} is {c}, outside 0..={max_conjuncts}"),
                ));
            }
            if c > 1 && self.and_node.is_none() {
                return Err(Error::invalid(
                    "n_conjuncts",
                    format!(
                        "conjunction {i} has {c} conjuncts and this encoder has no AND node \
                         (it embeds single DFAs only)"
                    ),
                ));
            }
            starts.push(starts[i] + (c as usize).max(1));
        }
        // The conjuncts, gathered into consecutive rows (an empty conjunction: the one-state
        // accepting DFA).
        let used = starts[g];
        let (mut t, mut acc, mut n) = (
            vec![0u8; used * s * k],
            vec![false; used * s],
            vec![1i64; used],
        );
        let mut next = 0;
        for (i, &c) in n_conjuncts.iter().enumerate() {
            if c == 0 {
                acc[next * s] = true;
                next += 1;
                continue;
            }
            for j in 0..c as usize {
                let r = i * max_conjuncts + j;
                t[next * s * k..(next + 1) * s * k]
                    .copy_from_slice(&transitions[r * s * k..(r + 1) * s * k]);
                acc[next * s..(next + 1) * s].copy_from_slice(&accepting[r * s..(r + 1) * s]);
                n[next] = n_states[r];
                next += 1;
            }
        }
        let compact = Shape {
            batch: used,
            ..shape
        };
        self.check_rows(compact, &t, &acc, &n)?;
        let rows = Rows {
            s,
            k,
            transitions: &t,
            accepting: &acc,
            n_states: &n,
        };
        match &self.and_node {
            None => self.rows_pass(&rows, used, Readout::Embedding, out),
            Some(node) => self.and_pass(node, &rows, &starts, out),
        }
        Ok(())
    }

    fn check_rows(
        &self,
        shape: Shape,
        transitions: &[u8],
        accepting: &[bool],
        n_states: &[i64],
    ) -> Result<()> {
        let (b, s, k) = (shape.batch, shape.max_states, shape.n_tokens);
        shape.validate()?;
        if k != self.shape.n_tokens {
            return Err(Error::invalid(
                "transitions",
                format!(
                    "the DFAs have {k} tokens, the encoder was built for {}",
                    self.shape.n_tokens
                ),
            ));
        }
        check("transitions", transitions.len(), b * s * k)?;
        check("accepting", accepting.len(), b * s)?;
        check("n_states", n_states.len(), b)?;
        crate::dfa::batch::validate_rows(shape, transitions, n_states)
    }

    /// The rounds of `b` valid rows, each read out (`readout`) into its slice of `out`.
    fn rows_pass(&self, rows: &Rows<'_>, b: usize, readout: Readout, out: &mut [f32]) {
        let width = match readout {
            Readout::Embedding => self.shape.dim,
            Readout::Hidden => self.shape.hidden,
        };
        if b <= CHUNK {
            // One chunk: no hand-off to the thread pool (its wake-up costs more than the work).
            self.embed_chunk(rows, 0, b, &mut Scratch::default(), readout, out);
        } else {
            out.par_chunks_mut(CHUNK * width).enumerate().for_each_init(
                Scratch::default,
                |scratch, (c, o)| {
                    let b0 = c * CHUNK;
                    self.embed_chunk(rows, b0, b0 + o.len() / width, scratch, readout, o);
                },
            );
        }
    }

    /// Conjunction `g` holds rows `starts[g]..starts[g + 1]` (at least one) of `rows`: each
    /// row's rounds, then the AND node's round, then the readout of the AND node.
    fn and_pass(&self, node: &AndNode, rows: &Rows<'_>, starts: &[usize], out: &mut [f32]) {
        let (hid, dim) = (self.shape.hidden, self.shape.dim);
        let used = starts[starts.len() - 1];
        let mut h = vec![0f32; used * hid];
        self.rows_pass(rows, used, Readout::Hidden, &mut h);
        let groups = starts.len() - 1;
        let work = |g0: usize, o: &mut [f32]| {
            let g1 = g0 + o.len() / dim;
            self.and_round(node, rows, &h, &starts[g0..=g1], o);
        };
        if groups <= CHUNK {
            work(0, out);
        } else {
            out.par_chunks_mut(CHUNK * dim)
                .enumerate()
                .for_each(|(c, o)| work(c * CHUNK, o));
        }
    }

    /// The AND node's round and readout for the conjunctions delimited by `starts` (global row
    /// indices into `rows` and `h`, the initial states' node states after their rounds).
    fn and_round(
        &self,
        node: &AndNode,
        rows: &Rows<'_>,
        h: &[f32],
        starts: &[usize],
        out: &mut [f32],
    ) {
        let EncoderShape {
            hidden: hid,
            heads,
            dim,
            ..
        } = self.shape;
        let f = heads * hid;
        let (s, k) = (rows.s, rows.k);
        let (r0, r1) = (starts[0], starts[starts.len() - 1]);
        let mut hw = vec![0f32; (r1 - r0) * 3 * f];
        gemm::<Plain>(
            &h[r0 * hid..r1 * hid],
            r1 - r0,
            hid,
            &self.w_h,
            3 * f,
            f..3 * f,
            &mut hw,
        );
        let mut alpha = Vec::new();
        let (mut acc, zero) = (vec![0f32; hid], vec![0f32; hid]);
        for (gi, o) in out.chunks_exact_mut(dim).enumerate() {
            let (c0, c1) = (starts[gi], starts[gi + 1]);
            let n = c1 - c0;
            let code = |r: usize| {
                let t = &rows.transitions[r * s * k..r * s * k + k];
                node_code(true, rows.accepting[r * s], t.iter().all(|&x| x == 0)) as usize
            };
            alpha.clear();
            alpha.resize(n * heads, 0f32);
            for (j, r) in (c0..c1).enumerate() {
                let (att, tw) = (
                    &node.att[code(r) * f..][..f],
                    &hw[(r - r0) * 3 * f..][..3 * f],
                );
                for hd in 0..heads {
                    let o = hd * hid;
                    alpha[j * heads + hd] = attention_logit::<Plain>(
                        &att[o..o + hid],
                        &tw[f + o..f + o + hid],
                        &zero,
                        &self.a,
                    );
                }
            }
            softmax(&mut alpha, n, heads);
            acc.iter_mut().for_each(|x| *x = 0.0);
            for (j, r) in (c0..c1).enumerate() {
                let (msg, tw) = (
                    &node.msg[code(r) * f..][..f],
                    &hw[(r - r0) * 3 * f..][..3 * f],
                );
                for hd in 0..heads {
                    let o = hd * hid;
                    let w = alpha[j * heads + hd];
                    axpy_sum::<Plain>(
                        &mut acc,
                        w,
                        &msg[o..o + hid],
                        &tw[2 * f + o..2 * f + o + hid],
                    );
                }
            }
            o.iter_mut().for_each(|x| *x = 0.0);
            for (i, &x) in acc.iter().enumerate() {
                let hi = tanh(x);
                for (z, &g) in o.iter_mut().zip(&self.g[i * dim..(i + 1) * dim]) {
                    *z += hi * g;
                }
            }
        }
    }

    fn embed_chunk(
        &self,
        rows: &Rows<'_>,
        b0: usize,
        b1: usize,
        sc: &mut Scratch,
        readout: Readout,
        out: &mut [f32],
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                unsafe { self.embed_chunk_avx2(rows, b0, b1, sc, readout, out) };
                return;
            }
        }
        self.embed_chunk_impl::<Plain>(rows, b0, b1, sc, readout, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn embed_chunk_avx2(
        &self,
        rows: &Rows<'_>,
        b0: usize,
        b1: usize,
        sc: &mut Scratch,
        readout: Readout,
        out: &mut [f32],
    ) {
        self.embed_chunk_impl::<Fused>(rows, b0, b1, sc, readout, out);
    }

    #[inline(always)]
    fn embed_chunk_impl<M: Madd>(
        &self,
        rows: &Rows<'_>,
        b0: usize,
        b1: usize,
        sc: &mut Scratch,
        readout: Readout,
        out: &mut [f32],
    ) {
        let EncoderShape {
            hidden: hid,
            heads,
            dim,
            max_rounds,
            ..
        } = self.shape;
        let f = heads * hid;
        let (s, k) = (rows.s, rows.k);
        sc.pack(rows, b0, b1, max_rounds.unwrap_or(usize::MAX));
        let n_nodes = sc.node_code.len();
        // Per-edge constants: features and tokens of the edge, h0 of both ends.
        let n_edges = sc.edge_tgt.len();
        sc.att_c.clear();
        sc.att_c.resize(n_edges * f, 0.0);
        sc.msg_c.clear();
        sc.msg_c.resize(n_edges * f, 0.0);
        for i in 0..n_nodes {
            let cs = sc.node_code[i] as usize;
            for e in sc.edge_start[i] as usize..sc.edge_start[i + 1] as usize {
                let ct = sc.edge_tgt_code[e] as usize;
                let att = &mut sc.att_c[e * f..(e + 1) * f];
                let msg = &mut sc.msg_c[e * f..(e + 1) * f];
                for d in 0..f {
                    att[d] = self.c_src[cs * f + d] + self.c_tgt[ct * f + d];
                    msg[d] = self.d_src[cs * f + d] + self.d_tgt[ct * f + d];
                }
                let (row, q) = (sc.edge_row[e] as usize, sc.edge_src_state[e] as usize);
                let t = rows.transitions[(row * s + q) * k..(row * s + q + 1) * k].iter();
                let target = sc.edge_tgt_state[e];
                for (a, &x) in t.enumerate() {
                    if x == target {
                        let (ta, tm) = (
                            &self.t_att[a * f..(a + 1) * f],
                            &self.t_msg[a * f..(a + 1) * f],
                        );
                        for d in 0..f {
                            att[d] += ta[d];
                            msg[d] += tm[d];
                        }
                    }
                }
            }
        }
        // Node states start at h0.
        sc.h.clear();
        sc.h.resize(n_nodes * hid, 0.0);
        for i in 0..n_nodes {
            let c = sc.node_code[i] as usize;
            sc.h[i * hid..(i + 1) * hid].copy_from_slice(&self.h0[c * hid..(c + 1) * hid]);
        }
        sc.h_new.clear();
        sc.h_new.resize(n_nodes * hid, 0.0);
        sc.hw.clear();
        sc.hw.resize(n_nodes * 3 * f, 0.0);
        let mut logits: Vec<f32> = Vec::new();
        let mut acc = vec![0f32; hid];
        for r in 0..sc.rounds.len() {
            let (c_out, c_in) = sc.rounds[r];
            let (c_out, c_in) = (c_out as usize, c_in as usize);
            // Sources need the first F columns (their attention term), targets the other 2F.
            let (h, hw) = (&sc.h[..c_in * hid], &mut sc.hw[..c_in * 3 * f]);
            gemm::<M>(h, c_out, hid, &self.w_h, 3 * f, 0..f, hw);
            gemm::<M>(h, c_in, hid, &self.w_h, 3 * f, f..3 * f, hw);
            let sink_r = |c: usize| (c * (MAX_ROUNDS + 1) + r) * 3 * f;
            for i in 0..c_out {
                let (e0, e1) = (sc.edge_start[i] as usize, sc.edge_start[i + 1] as usize);
                let ne = e1 - e0;
                logits.clear();
                logits.resize(ne * heads, 0.0);
                let hs = &sc.hw[i * 3 * f..i * 3 * f + f];
                for (j, e) in (e0..e1).enumerate() {
                    let tw = match sc.edge_tgt[e] {
                        Target::Node(t) => &sc.hw[t as usize * 3 * f..(t as usize + 1) * 3 * f],
                        Target::Sink(c) => &self.sink_hw[sink_r(c as usize)..][..3 * f],
                    };
                    let att = &sc.att_c[e * f..(e + 1) * f];
                    for hd in 0..heads {
                        let o = hd * hid;
                        logits[j * heads + hd] = attention_logit::<M>(
                            &att[o..o + hid],
                            &hs[o..o + hid],
                            &tw[f + o..f + o + hid],
                            &self.a,
                        );
                    }
                }
                // Softmax over the node's edges, per head.
                softmax(&mut logits, ne, heads);
                acc.iter_mut().for_each(|x| *x = 0.0);
                for (j, e) in (e0..e1).enumerate() {
                    let tw = match sc.edge_tgt[e] {
                        Target::Node(t) => &sc.hw[t as usize * 3 * f..(t as usize + 1) * 3 * f],
                        Target::Sink(c) => &self.sink_hw[sink_r(c as usize)..][..3 * f],
                    };
                    let msg = &sc.msg_c[e * f..(e + 1) * f];
                    let hm = &tw[2 * f..];
                    for hd in 0..heads {
                        let o = hd * hid;
                        let w = logits[j * heads + hd];
                        axpy_sum::<M>(&mut acc, w, &msg[o..o + hid], &hm[o..o + hid]);
                    }
                }
                for (dst, &x) in sc.h_new[i * hid..(i + 1) * hid].iter_mut().zip(&acc) {
                    *dst = tanh(x);
                }
            }
            sc.h[..c_out * hid].copy_from_slice(&sc.h_new[..c_out * hid]);
        }
        if let Readout::Hidden = readout {
            for (j, o) in out.chunks_exact_mut(hid).enumerate() {
                let node = sc.readout[j] as usize;
                o.copy_from_slice(&sc.h[node * hid..(node + 1) * hid]);
            }
            return;
        }
        for (j, o) in out.chunks_exact_mut(dim).enumerate() {
            let node = sc.readout[j] as usize;
            let h = &sc.h[node * hid..(node + 1) * hid];
            o.iter_mut().for_each(|x| *x = 0.0);
            for (i, &hi) in h.iter().enumerate() {
                for (x, &g) in o.iter_mut().zip(&self.g[i * dim..(i + 1) * dim]) {
                    *x = M::madd(hi, g, *x);
                }
            }
        }
        debug_assert_eq!(out.len(), (b1 - b0) * dim);
    }
}

fn check(arg: &'static str, got: usize, want: usize) -> Result<()> {
    if got == want {
        Ok(())
    } else {
        Err(Error::invalid(
            arg,
            format!("expected {want} entries, got {got}"),
        ))
    }
}

/// What a pass over rows writes for each row.
#[derive(Clone, Copy, Debug)]
enum Readout {
    /// The embedding: the readout of the initial state (`dim` wide).
    Embedding,
    /// The initial state's node state after the rounds (`hidden` wide).
    Hidden,
}

/// Softmax over `n` entries for each of `heads` interleaved columns (`x[j * heads + hd]`).
#[inline(always)]
pub(crate) fn softmax(x: &mut [f32], n: usize, heads: usize) {
    for hd in 0..heads {
        let mut mx = f32::NEG_INFINITY;
        for j in 0..n {
            mx = mx.max(x[j * heads + hd]);
        }
        let mut sum = 0f32;
        for j in 0..n {
            let e = (x[j * heads + hd] - mx).exp();
            x[j * heads + hd] = e;
            sum += e;
        }
        for j in 0..n {
            x[j * heads + hd] /= sum;
        }
    }
}

fn to_f64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| f64::from(x)).collect()
}

fn add(x: &mut [f64], y: &[f64]) {
    for (a, b) in x.iter_mut().zip(y) {
        *a += b;
    }
}

fn store(dst: &mut [f32], src: &[f64]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = *s as f32;
    }
}

/// Multiply-add, fused where the CPU allows (the choice is made once per process).
trait Madd {
    fn madd(a: f32, b: f32, c: f32) -> f32;
}

struct Fused;
impl Madd for Fused {
    #[inline(always)]
    fn madd(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

struct Plain;
impl Madd for Plain {
    #[inline(always)]
    fn madd(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

/// `a · LeakyReLU(att + hs + ht, 0.2)` over one head's `hidden` entries, in a fixed order.
#[inline(always)]
fn attention_logit<M: Madd>(att: &[f32], hs: &[f32], ht: &[f32], a: &[f32]) -> f32 {
    const L: usize = 8;
    let mut part = [0f32; L];
    let chunks = att
        .chunks_exact(L)
        .zip(hs.chunks_exact(L))
        .zip(ht.chunks_exact(L))
        .zip(a.chunks_exact(L));
    for (((at, hs), ht), aa) in chunks {
        for l in 0..L {
            let v = at[l] + hs[l] + ht[l];
            // LeakyReLU with slope 0.2 < 1 is max(v, 0.2 v)
            part[l] = M::madd(aa[l], v.max(0.2 * v), part[l]);
        }
    }
    let mut s = 0f32;
    let tail = att.len() / L * L;
    for d in tail..att.len() {
        let v = att[d] + hs[d] + ht[d];
        s = M::madd(a[d], v.max(0.2 * v), s);
    }
    part.iter().sum::<f32>() + s
}

/// `tanh` as a rational function (Eigen's float approximation, within 4e-7 of the exact
/// value); unlike libm's it vectorises, and the encoder evaluates it for every node state.
#[inline(always)]
fn tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    const A: [f32; 7] = [
        4.893_524_6e-3,
        6.372_619_3e-4,
        1.485_722_4e-5,
        5.122_297e-8,
        -8.604_672e-11,
        2.000_188e-13,
        -2.760_768_5e-16,
    ];
    const B: [f32; 4] = [4.893_525e-3, 2.268_434_6e-3, 1.185_347_1e-4, 1.198_258_4e-6];
    let c = x.clamp(-CLAMP, CLAMP);
    let x2 = c * c;
    let mut p = A[6];
    for &a in A[..6].iter().rev() {
        p = p * x2 + a;
    }
    p *= c;
    let mut q = B[3];
    for &b in B[..3].iter().rev() {
        q = q * x2 + b;
    }
    if x.abs() < 4e-4 {
        x
    } else {
        p / q
    }
}

/// `acc += w * (x + y)` elementwise.
#[inline(always)]
fn axpy_sum<M: Madd>(acc: &mut [f32], w: f32, x: &[f32], y: &[f32]) {
    for ((o, &a), &b) in acc.iter_mut().zip(x).zip(y) {
        *o = M::madd(w, a + b, *o);
    }
}

/// `y[rows, cols] = x[rows, k] @ w[k, cols]` for the column range `cols` of `w` (row length
/// `n`); `y` has row length `n` too (other columns untouched). `matrixmultiply` picks its
/// AVX2/FMA kernels at run time; each entry's summation order does not depend on the other
/// rows, so a row's result does not depend on the batch.
#[inline(always)]
fn gemm<M: Madd>(
    x: &[f32],
    rows: usize,
    k: usize,
    w: &[f32],
    n: usize,
    cols: std::ops::Range<usize>,
    y: &mut [f32],
) {
    let width = cols.end - cols.start;
    if rows == 0 || width == 0 {
        return;
    }
    assert!(x.len() >= rows * k && w.len() >= k * n && cols.end <= n);
    assert!(y.len() >= (rows - 1) * n + cols.end);
    // SAFETY: the asserts above keep every access of the strided views inside the slices.
    unsafe {
        matrixmultiply::sgemm(
            rows,
            k,
            width,
            1.0,
            x.as_ptr(),
            k as isize,
            1,
            w.as_ptr().add(cols.start),
            n as isize,
            1,
            0.0,
            y.as_mut_ptr().add(cols.start),
            n as isize,
            1,
        );
    }
}

struct Rows<'a> {
    s: usize,
    k: usize,
    transitions: &'a [u8],
    accepting: &'a [bool],
    n_states: &'a [i64],
}

/// Where an edge leads: a node of the chunk, or one of the shared sinks.
#[derive(Clone, Copy, Debug)]
enum Target {
    Node(u32),
    Sink(u8),
}

/// Per-thread buffers, reused from chunk to chunk.
#[derive(Default)]
struct Scratch {
    // nodes (sorted by L descending)
    node_code: Vec<u8>,
    // edges, grouped by source node in node order
    edge_start: Vec<u32>,
    edge_tgt: Vec<Target>,
    edge_tgt_code: Vec<u8>,
    edge_row: Vec<u32>,
    edge_src_state: Vec<u8>,
    edge_tgt_state: Vec<u8>,
    readout: Vec<u32>,
    rounds: Vec<(u32, u32)>, // (c_out, c_in) per round
    att_c: Vec<f32>,
    msg_c: Vec<f32>,
    h: Vec<f32>,
    h_new: Vec<f32>,
    hw: Vec<f32>,
    // packing temporaries
    cand: Vec<(u32, u32, u8, u8)>, // (L, row, state, code)
    index: Vec<i64>,
    dist: Vec<u16>,
    queue: Vec<u8>,
    slot: Vec<i32>,
}

impl Scratch {
    /// Builds the node and edge lists of rows `b0..b1`.
    fn pack(&mut self, rows: &Rows<'_>, b0: usize, b1: usize, max_rounds: usize) {
        let (s, k) = (rows.s, rows.k);
        self.cand.clear();
        self.index.clear();
        self.index.resize((b1 - b0) * s, -1);
        let mut r_max = 0usize;
        for row in b0..b1 {
            let n = rows.n_states[row] as usize;
            let t = &rows.transitions[row * s * k..(row + 1) * s * k];
            let acc = &rows.accepting[row * s..(row + 1) * s];
            let rounds = n.min(max_rounds);
            r_max = r_max.max(rounds);
            // BFS distances from the initial state.
            self.dist.clear();
            self.dist.resize(n, u16::MAX);
            self.queue.clear();
            self.dist[0] = 0;
            self.queue.push(0);
            let mut head = 0;
            while head < self.queue.len() {
                let q = self.queue[head] as usize;
                head += 1;
                for &x in &t[q * k..(q + 1) * k] {
                    if self.dist[x as usize] == u16::MAX {
                        self.dist[x as usize] = self.dist[q] + 1;
                        self.queue.push(x);
                    }
                }
            }
            for q in 0..n {
                let out = &t[q * k..(q + 1) * k];
                let self_loop = out.iter().all(|&x| x as usize == q);
                let code = node_code(q == 0, acc[q], self_loop);
                if q > 0 && self_loop {
                    continue; // a shared sink
                }
                let d = usize::from(self.dist[q]);
                let l = rounds.saturating_sub(d) as u32;
                self.cand.push((l, (row - b0) as u32, q as u8, code));
            }
        }
        // Stable sort by L descending (then row, then state).
        self.cand
            .sort_by(|x, y| y.0.cmp(&x.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
        self.node_code.clear();
        for (i, &(_, row, q, code)) in self.cand.iter().enumerate() {
            self.index[row as usize * s + q as usize] = i as i64;
            self.node_code.push(code);
        }
        self.readout.clear();
        for row in 0..b1 - b0 {
            self.readout.push(self.index[row * s] as u32);
        }
        // Edges of each node: its distinct targets, in token order of first appearance.
        self.edge_start.clear();
        self.edge_tgt.clear();
        self.edge_tgt_code.clear();
        self.edge_row.clear();
        self.edge_src_state.clear();
        self.edge_tgt_state.clear();
        self.slot.clear();
        self.slot.resize(s, -1);
        for &(_, row, q, _) in &self.cand {
            self.edge_start.push(self.edge_tgt.len() as u32);
            let grow = b0 + row as usize;
            let t = &rows.transitions[grow * s * k..(grow + 1) * s * k];
            let acc = &rows.accepting[grow * s..(grow + 1) * s];
            let first = self.edge_tgt.len();
            for &x in &t[q as usize * k..(q as usize + 1) * k] {
                let xi = x as usize;
                if self.slot[xi] >= 0 {
                    continue;
                }
                self.slot[xi] = (self.edge_tgt.len() - first) as i32;
                let out = &t[xi * k..(xi + 1) * k];
                let self_loop = out.iter().all(|&y| y as usize == xi);
                let code = node_code(xi == 0, acc[xi], self_loop);
                let target = if xi > 0 && self_loop {
                    Target::Sink(SINK_CODES.iter().position(|&c| c == code as usize).unwrap() as u8)
                } else {
                    Target::Node(self.index[row as usize * s + xi] as u32)
                };
                self.edge_tgt.push(target);
                self.edge_tgt_code.push(code);
                self.edge_row.push(grow as u32);
                self.edge_src_state.push(q);
                self.edge_tgt_state.push(x);
            }
            for &x in &t[q as usize * k..(q as usize + 1) * k] {
                self.slot[x as usize] = -1;
            }
        }
        self.edge_start.push(self.edge_tgt.len() as u32);
        // Round r updates the nodes with L > r from those with L >= r.
        self.rounds.clear();
        for r in 0..r_max {
            let c_out = self.cand.partition_point(|c| c.0 as usize > r);
            let c_in = self.cand.partition_point(|c| c.0 as usize >= r);
            self.rounds.push((c_out as u32, c_in as u32));
        }
    }
}

/// The node-feature code: bit 0 initial, 1 accepting, 2 rejecting (non-accepting sink), 3 other.
fn node_code(initial: bool, accepting: bool, self_loop: bool) -> u8 {
    let reject = !accepting && self_loop;
    u8::from(initial)
        | u8::from(accepting) << 1
        | u8::from(reject) << 2
        | u8::from(!accepting && !reject) << 3
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) - 0.5
    }

    fn random_encoder(k: usize) -> Encoder {
        encoder_with(k, false)
    }

    fn encoder_with(k: usize, and_node: bool) -> Encoder {
        let (hid, heads, dim) = (8, 2, 4);
        let f = hid * heads;
        let mut seed = 7;
        let mut v = |n: usize| (0..n).map(|_| lcg(&mut seed)).collect::<Vec<f32>>();
        let (lh, le, wa, wm, a, g) = (
            v(4 * hid),
            v((k + 8) * hid),
            v(5 * hid * f),
            v(3 * hid * f),
            v(hid),
            v(hid * dim),
        );
        let (h0, edge) = (v(hid), v(hid));
        Encoder::new(
            EncoderShape {
                n_tokens: k,
                hidden: hid,
                heads,
                dim,
                max_rounds: None,
            },
            Weights {
                linear_h: &lh,
                linear_e: &le,
                w_a: &wa,
                w_m: &wm,
                a: &a,
                g_embed: &g,
                and_node: and_node.then_some(AndWeights {
                    h0: &h0,
                    edge: &edge,
                }),
            },
        )
        .unwrap()
    }

    #[test]
    fn embedding_does_not_depend_on_the_batch() {
        let enc = random_encoder(2);
        // 0 --a--> 1 (accepting sink), b stays; and a 3-state chain with a rejecting sink.
        let t = [1u8, 0, 1, 1, 2, 2, /**/ 1, 2, 2, 2, 2, 2];
        let acc = [false, true, false, false, false, false];
        let n = [2i64, 3];
        let shape = Shape {
            batch: 2,
            max_states: 3,
            n_tokens: 2,
        };
        let mut both = vec![0f32; 8];
        enc.embed(shape, &t, &acc, &n, &mut both).unwrap();
        let one = Shape { batch: 1, ..shape };
        let mut second = vec![0f32; 4];
        enc.embed(one, &t[6..], &acc[3..], &n[1..], &mut second)
            .unwrap();
        assert_eq!(&both[4..], &second[..]);
        assert!(both.iter().all(|x| x.is_finite()));
        assert_ne!(&both[..4], &both[4..]);
    }

    #[test]
    fn fast_tanh_is_accurate() {
        let mut worst = 0f64;
        for i in -120_000..=120_000 {
            let x = i as f32 * 1e-4;
            let err = (f64::from(tanh(x)) - f64::from(x).tanh()).abs();
            worst = worst.max(err);
        }
        assert!(worst < 4e-7, "max error {worst}");
        assert_eq!(tanh(0.0), 0.0);
        assert_eq!(tanh(-30.0), -tanh(30.0));
    }

    #[test]
    fn bad_rows_are_refused() {
        let enc = random_encoder(2);
        let shape = Shape {
            batch: 1,
            max_states: 2,
            n_tokens: 2,
        };
        let mut out = vec![0f32; 4];
        let err = enc.embed(shape, &[1, 1, 1, 1], &[false; 2], &[1], &mut out);
        assert!(matches!(
            err,
            Err(Error::Invalid {
                arg: "transitions",
                ..
            })
        ));
        let err = enc.embed(shape, &[0, 0, 1, 1], &[false; 2], &[3], &mut out);
        assert!(matches!(
            err,
            Err(Error::Invalid {
                arg: "n_states",
                ..
            })
        ));
        let wide = Shape {
            n_tokens: 3,
            ..shape
        };
        let err = enc.embed(wide, &[0; 6], &[false; 2], &[1], &mut out);
        assert!(matches!(
            err,
            Err(Error::Invalid {
                arg: "transitions",
                ..
            })
        ));
    }

    /// Three DFAs over 2 tokens (capacity 3): reach a, a chain into a rejecting sink, and the
    /// one-state accepting DFA.
    fn three_rows() -> (Shape, Vec<u8>, Vec<bool>, Vec<i64>) {
        let t = vec![
            1u8, 0, 1, 1, 2, 2, /**/ 1, 2, 2, 2, 2, 2, /**/ 0, 0, 1, 1, 2, 2,
        ];
        let acc = vec![false, true, false, false, false, false, true, false, false];
        let shape = Shape {
            batch: 3,
            max_states: 3,
            n_tokens: 2,
        };
        (shape, t, acc, vec![2, 3, 1])
    }

    #[test]
    fn and_node_reads_a_dfa_as_the_conjunction_of_one() {
        let enc = encoder_with(2, true);
        assert!(enc.has_and_node() && !random_encoder(2).has_and_node());
        let (shape, t, acc, n) = three_rows();
        let mut rows = vec![0f32; 12];
        enc.embed(shape, &t, &acc, &n, &mut rows).unwrap();
        let mut conj = vec![0f32; 12];
        enc.embed_conjunctions(shape, 1, &t, &acc, &n, &[1, 1, 1], &mut conj)
            .unwrap();
        assert_eq!(rows, conj);
        // No conjunct: the conjunction of the one-state accepting DFA (row 2).
        let mut empty = vec![0f32; 4];
        let one = Shape { batch: 1, ..shape };
        enc.embed_conjunctions(one, 1, &t[..6], &acc[..3], &n[..1], &[0], &mut empty)
            .unwrap();
        assert_eq!(&empty[..], &rows[8..]);
        // The AND node changes the readout.
        let mut plain = vec![0f32; 12];
        random_encoder(2)
            .embed(shape, &t, &acc, &n, &mut plain)
            .unwrap();
        assert_ne!(plain, rows);
    }

    #[test]
    fn conjunction_embeddings_do_not_depend_on_the_batch() {
        let enc = encoder_with(2, true);
        let (_, t, acc, n) = three_rows();
        // Two conjunctions of 3 slots: {row 0, row 1} and {row 1}; padding slots unread.
        let pick = [0usize, 1, 2, 1, 0, 0];
        let mut tt = Vec::new();
        let mut aa = Vec::new();
        let mut nn = Vec::new();
        for &r in &pick {
            tt.extend_from_slice(&t[r * 6..(r + 1) * 6]);
            aa.extend_from_slice(&acc[r * 3..(r + 1) * 3]);
            nn.push(n[r]);
        }
        let shape = Shape {
            batch: 6,
            max_states: 3,
            n_tokens: 2,
        };
        let mut both = vec![0f32; 8];
        enc.embed_conjunctions(shape, 3, &tt, &aa, &nn, &[2, 1], &mut both)
            .unwrap();
        let mut second = vec![0f32; 4];
        let half = Shape { batch: 3, ..shape };
        enc.embed_conjunctions(half, 3, &tt[18..], &aa[9..], &nn[3..], &[1], &mut second)
            .unwrap();
        assert_eq!(&both[4..], &second[..]);
        let mut single = vec![0f32; 4];
        let one = Shape { batch: 1, ..shape };
        enc.embed(one, &t[6..12], &acc[3..6], &n[1..2], &mut single)
            .unwrap();
        assert_eq!(second, single);
        assert_ne!(&both[..4], &both[4..]);
        assert!(both.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn bad_conjunctions_are_refused() {
        let (shape, t, acc, n) = three_rows();
        let mut out = vec![0f32; 4];
        let err = random_encoder(2).embed_conjunctions(shape, 3, &t, &acc, &n, &[2], &mut out);
        assert!(
            matches!(err, Err(Error::Invalid { arg: "n_conjuncts", msg }) if msg.contains("no AND node"))
        );
        let enc = encoder_with(2, true);
        for (c, nc) in [(3, vec![4i64]), (3, vec![-1]), (2, vec![1])] {
            let err = enc.embed_conjunctions(shape, c, &t, &acc, &n, &nc, &mut out);
            assert!(
                matches!(
                    err,
                    Err(Error::Invalid {
                        arg: "n_conjuncts",
                        ..
                    })
                ),
                "{nc:?}"
            );
        }
        let mut bad = t.clone();
        bad[0] = 2; // a transition to a padding state of row 0
        let err = enc.embed_conjunctions(shape, 3, &bad, &acc, &n, &[3], &mut out);
        assert!(matches!(
            err,
            Err(Error::Invalid {
                arg: "transitions",
                ..
            })
        ));
    }
}
