//! The message-passing rounds of the encoder with their gradient, for training.
//!
//! The torch module computes everything around the rounds (node and edge features, the terms
//! that do not depend on the node states, the readout) with autograd; the rounds themselves are
//! one custom autograd function whose forward and backward are [`rounds_forward`] and
//! [`rounds_backward`]. The graph is packed as in the torch code: nodes sorted so that round `r`
//! updates the first `c_out` nodes from the first `c_in`, over the first `n_e` edges (sorted by
//! source). Per edge `e = (v → t)` and head `h`:
//!
//! ```text
//! pre_e   = att_e + H_v W_s + H_t W_t                       (att: the constant terms)
//! logit_eh = a · LeakyReLU(pre_e[h], 0.2);  α_eh = softmax over the edges of v
//! H'_v    = tanh(Σ_e Σ_h α_eh (msg_e + H_t W_m)[h])
//! ```
//!
//! The forward keeps the node states and their projections of every round; the backward
//! recomputes the per-edge intermediates from them. Accumulation order is fixed, so gradients are reproducible.

// Index loops mirror the formulas.
#![allow(clippy::needless_range_loop)]

use super::{attention_logit, gemm, tanh, Fused, Madd, Plain};
use crate::error::{Error, Result};

/// The packed graph and the dimensions of one call.
#[derive(Clone, Copy, Debug)]
pub struct Rounds<'a> {
    /// Number of nodes `N`.
    pub n_nodes: usize,
    /// Width of node states.
    pub hidden: usize,
    /// Attention heads.
    pub heads: usize,
    /// Source node of each edge, non-decreasing.
    pub src: &'a [i64],
    /// Target node of each edge.
    pub tgt: &'a [i64],
    /// `(c_out, c_in, n_e)` of each round: nodes updated, nodes read, edges used.
    pub plan: &'a [[i64; 3]],
}

/// The parameters of the rounds, JAX layout (`[in, out]`).
#[derive(Clone, Copy, Debug)]
pub struct RoundWeights<'a> {
    /// `att [E, F]`: the attention terms that do not depend on node states.
    pub att: &'a [f32],
    /// `msg [E, F]`: the message terms that do not depend on node states.
    pub msg: &'a [f32],
    /// `w_s [hidden, F]`: the source-state block of `W_a`.
    pub w_s: &'a [f32],
    /// `w_tm [hidden, 2F]`: the target-state blocks of `W_a` and `W_m`, side by side.
    pub w_tm: &'a [f32],
    /// `a [hidden]`.
    pub a: &'a [f32],
}

/// Gradients returned by [`rounds_backward`] (same layouts as the inputs).
#[derive(Clone, Debug, Default)]
pub struct RoundGrads {
    /// `[N, hidden]`: gradient with respect to the initial states.
    pub h0: Vec<f32>,
    /// `[E, F]`.
    pub att: Vec<f32>,
    /// `[E, F]`.
    pub msg: Vec<f32>,
    /// `[hidden, F]`.
    pub w_s: Vec<f32>,
    /// `[hidden, 2F]`.
    pub w_tm: Vec<f32>,
    /// `[hidden]`.
    pub a: Vec<f32>,
}

impl Rounds<'_> {
    fn validate(&self, w: &RoundWeights<'_>) -> Result<Vec<usize>> {
        let (n, hid, f) = (self.n_nodes, self.hidden, self.heads * self.hidden);
        let e = self.src.len();
        if self.tgt.len() != e {
            return Err(Error::invalid(
                "tgt",
                "must have one entry per edge, as src",
            ));
        }
        for (name, got, want) in [
            ("att", w.att.len(), e * f),
            ("msg", w.msg.len(), e * f),
            ("w_s", w.w_s.len(), hid * f),
            ("w_tm", w.w_tm.len(), hid * 2 * f),
            ("a", w.a.len(), hid),
        ] {
            if got != want {
                return Err(Error::invalid(
                    name,
                    format!("expected {want} entries, got {got}"),
                ));
            }
        }
        let mut start = vec![0usize; n + 1];
        let mut prev = 0i64;
        for (i, (&s, &t)) in self.src.iter().zip(self.tgt).enumerate() {
            if s < prev || s as usize >= n || t < 0 || t as usize >= n {
                return Err(Error::invalid(
                    "src",
                    format!("edge {i}: src must be sorted and both ends in 0..{n}"),
                ));
            }
            prev = s;
            start[s as usize + 1] += 1;
        }
        for v in 0..n {
            start[v + 1] += start[v];
        }
        for (r, &[c_out, c_in, n_e]) in self.plan.iter().enumerate() {
            let (c_out, c_in, n_e) = (c_out as usize, c_in as usize, n_e as usize);
            if c_out > c_in || c_in > n || n_e != start[c_out] {
                return Err(Error::invalid(
                    "plan",
                    format!("round {r}: need c_out <= c_in <= N and n_e = edges of the first c_out nodes"),
                ));
            }
            if let Some(&t) = self.tgt[..n_e].iter().find(|&&t| t as usize >= c_in) {
                return Err(Error::invalid(
                    "plan",
                    format!("round {r}: an edge reads node {t}, beyond c_in = {c_in}"),
                ));
            }
        }
        Ok(start)
    }
}

/// What the forward keeps for the backward.
#[derive(Clone, Debug, Default)]
pub struct Saved {
    /// `[R + 1, N, hidden]`: the states after each round (entry 0 is `h0`, the last the output).
    pub states: Vec<f32>,
    /// The projections of each round, concatenated: `[c_out, F]` then `[c_in, 2F]` per round.
    pub proj: Vec<f32>,
}

/// Runs the rounds from `h0 [N, hidden]`.
///
/// # Errors
/// [`Error::Invalid`] if a buffer has the wrong length or the plan does not fit the graph.
pub fn rounds_forward(g: &Rounds<'_>, h0: &[f32], w: &RoundWeights<'_>) -> Result<Saved> {
    let start = g.validate(w)?;
    if h0.len() != g.n_nodes * g.hidden {
        return Err(Error::invalid("h0", "expected [N, hidden] entries"));
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            return Ok(unsafe { forward_avx2(g, &start, h0, w) });
        }
    }
    Ok(forward::<Plain>(g, &start, h0, w))
}

/// The length of [`Saved::proj`] for a plan.
pub fn proj_len(plan: &[[i64; 3]], f: usize) -> usize {
    plan.iter()
        .map(|&[c_out, c_in, _]| c_out as usize * f + c_in as usize * 2 * f)
        .sum()
}

/// The gradients of `⟨d_out, final states⟩`, from what [`rounds_forward`] saved.
///
/// # Errors
/// [`Error::Invalid`] if a buffer has the wrong length or the plan does not fit the graph.
pub fn rounds_backward(
    g: &Rounds<'_>,
    saved: (&[f32], &[f32]),
    w: &RoundWeights<'_>,
    d_out: &[f32],
) -> Result<RoundGrads> {
    let start = g.validate(w)?;
    let nh = g.n_nodes * g.hidden;
    let (states, proj) = saved;
    if states.len() != (g.plan.len() + 1) * nh || d_out.len() != nh {
        return Err(Error::invalid(
            "states",
            "expected [R + 1, N, hidden] states and [N, hidden] d_out",
        ));
    }
    if proj.len() != proj_len(g.plan, g.heads * g.hidden) {
        return Err(Error::invalid("proj", "does not match the plan"));
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            return Ok(unsafe { backward_avx2(g, &start, states, proj, w, d_out) });
        }
    }
    Ok(backward::<Plain>(g, &start, states, proj, w, d_out))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn forward_avx2(g: &Rounds<'_>, start: &[usize], h0: &[f32], w: &RoundWeights<'_>) -> Saved {
    forward::<Fused>(g, start, h0, w)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn backward_avx2(
    g: &Rounds<'_>,
    start: &[usize],
    states: &[f32],
    proj: &[f32],
    w: &RoundWeights<'_>,
    d_out: &[f32],
) -> RoundGrads {
    backward::<Fused>(g, start, states, proj, w, d_out)
}

/// The projections of one round's states: `hs [c_out, F]` (sources), `htm [c_in, 2F]`
/// (targets: attention then message blocks).
struct Projections<'a> {
    hs: &'a [f32],
    htm: &'a [f32],
}

/// Attention weights `α [edges of v, heads]` of node `v` (softmax per head), and optionally
/// the pre-activations `pre [edges of v, F]`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn attention<M: Madd>(
    v: usize,
    e0: usize,
    e1: usize,
    g: &Rounds<'_>,
    w: &RoundWeights<'_>,
    p: &Projections,
    alpha: &mut Vec<f32>,
    pre: Option<&mut Vec<f32>>,
) {
    let (hid, heads) = (g.hidden, g.heads);
    let f = heads * hid;
    let ne = e1 - e0;
    alpha.clear();
    alpha.resize(ne * heads, 0.0);
    let hs = &p.hs[v * f..(v + 1) * f];
    for (j, e) in (e0..e1).enumerate() {
        let t = g.tgt[e] as usize;
        let ht = &p.htm[t * 2 * f..t * 2 * f + f];
        let att = &w.att[e * f..(e + 1) * f];
        for hd in 0..heads {
            let o = hd * hid;
            alpha[j * heads + hd] =
                attention_logit::<M>(&att[o..o + hid], &hs[o..o + hid], &ht[o..o + hid], w.a);
        }
    }
    if let Some(pre) = pre {
        pre.clear();
        pre.resize(ne * f, 0.0);
        for (j, e) in (e0..e1).enumerate() {
            let t = g.tgt[e] as usize;
            let ht = &p.htm[t * 2 * f..t * 2 * f + f];
            let att = &w.att[e * f..(e + 1) * f];
            for d in 0..f {
                pre[j * f + d] = att[d] + hs[d] + ht[d];
            }
        }
    }
    super::softmax(alpha, ne, heads);
}

#[inline(always)]
fn forward<M: Madd>(g: &Rounds<'_>, start: &[usize], h0: &[f32], w: &RoundWeights<'_>) -> Saved {
    let (n, hid, heads) = (g.n_nodes, g.hidden, g.heads);
    let f = heads * hid;
    let nh = n * hid;
    let mut states = vec![0f32; (g.plan.len() + 1) * nh];
    states[..nh].copy_from_slice(h0);
    let mut proj = vec![0f32; proj_len(g.plan, f)];
    let mut offset = 0;
    let mut alpha = Vec::new();
    let mut acc = vec![0f32; hid];
    for (r, &[c_out, c_in, _]) in g.plan.iter().enumerate() {
        let (c_out, c_in) = (c_out as usize, c_in as usize);
        let (done, rest) = states.split_at_mut((r + 1) * nh);
        let h = &done[r * nh..];
        let h_next = &mut rest[..nh];
        h_next.copy_from_slice(h);
        let (hs, rest) = proj[offset..].split_at_mut(c_out * f);
        let htm = &mut rest[..c_in * 2 * f];
        offset += c_out * f + c_in * 2 * f;
        gemm::<M>(&h[..c_out * hid], c_out, hid, w.w_s, f, 0..f, hs);
        gemm::<M>(&h[..c_in * hid], c_in, hid, w.w_tm, 2 * f, 0..2 * f, htm);
        let p = Projections {
            hs: &*hs,
            htm: &*htm,
        };
        for v in 0..c_out {
            let (e0, e1) = (start[v], start[v + 1]);
            attention::<M>(v, e0, e1, g, w, &p, &mut alpha, None);
            acc.iter_mut().for_each(|x| *x = 0.0);
            for (j, e) in (e0..e1).enumerate() {
                let t = g.tgt[e] as usize;
                let hm = &p.htm[t * 2 * f + f..(t + 1) * 2 * f];
                let msg = &w.msg[e * f..(e + 1) * f];
                for hd in 0..heads {
                    let o = hd * hid;
                    super::axpy_sum::<M>(
                        &mut acc,
                        alpha[j * heads + hd],
                        &msg[o..o + hid],
                        &hm[o..o + hid],
                    );
                }
            }
            for (dst, &x) in h_next[v * hid..(v + 1) * hid].iter_mut().zip(&acc) {
                *dst = tanh(x);
            }
        }
    }
    Saved { states, proj }
}

#[inline(always)]
fn backward<M: Madd>(
    g: &Rounds<'_>,
    start: &[usize],
    states: &[f32],
    proj: &[f32],
    w: &RoundWeights<'_>,
    d_out: &[f32],
) -> RoundGrads {
    let (n, hid, heads) = (g.n_nodes, g.hidden, g.heads);
    let f = heads * hid;
    let nh = n * hid;
    let n_edges = g.src.len();
    let mut out = RoundGrads {
        h0: Vec::new(),
        att: vec![0.0; n_edges * f],
        msg: vec![0.0; n_edges * f],
        w_s: vec![0.0; hid * f],
        w_tm: vec![0.0; hid * 2 * f],
        a: vec![0.0; hid],
    };
    let mut dh_next = d_out.to_vec();
    let mut dh = vec![0f32; nh];
    let mut offsets = Vec::with_capacity(g.plan.len());
    let mut offset = 0;
    for &[c_out, c_in, _] in g.plan {
        offsets.push(offset);
        offset += c_out as usize * f + c_in as usize * 2 * f;
    }
    let (mut alpha, mut pre) = (Vec::new(), Vec::new());
    let (mut dhs, mut dhtm) = (Vec::new(), Vec::new());
    let mut dacc = vec![0f32; hid];
    let mut dalpha: Vec<f32> = Vec::new();
    for (r, &[c_out, c_in, _]) in g.plan.iter().enumerate().rev() {
        let (c_out, c_in) = (c_out as usize, c_in as usize);
        let h = &states[r * nh..(r + 1) * nh];
        let h_new = &states[(r + 1) * nh..(r + 2) * nh];
        let o = offsets[r];
        let p = Projections {
            hs: &proj[o..o + c_out * f],
            htm: &proj[o + c_out * f..o + c_out * f + c_in * 2 * f],
        };
        // Nodes not updated this round pass their gradient through.
        dh.iter_mut().for_each(|x| *x = 0.0);
        dh[c_out * hid..].copy_from_slice(&dh_next[c_out * hid..]);
        dhs.clear();
        dhs.resize(c_out * f, 0.0);
        dhtm.clear();
        dhtm.resize(c_in * 2 * f, 0.0);
        for v in 0..c_out {
            let (e0, e1) = (start[v], start[v + 1]);
            let ne = e1 - e0;
            for d in 0..hid {
                let y = h_new[v * hid + d];
                dacc[d] = dh_next[v * hid + d] * (1.0 - y * y);
            }
            attention::<M>(v, e0, e1, g, w, &p, &mut alpha, Some(&mut pre));
            // Messages: dM_eh = α_eh dacc, dα_eh = <M_eh, dacc>.
            dalpha.clear();
            dalpha.resize(ne * heads, 0.0);
            for (j, e) in (e0..e1).enumerate() {
                let t = g.tgt[e] as usize;
                let hm = &p.htm[t * 2 * f + f..(t + 1) * 2 * f];
                let msg = &w.msg[e * f..(e + 1) * f];
                let dmsg = &mut out.msg[e * f..(e + 1) * f];
                let dhm = &mut dhtm[t * 2 * f + f..(t + 1) * 2 * f];
                for hd in 0..heads {
                    let o = hd * hid;
                    let al = alpha[j * heads + hd];
                    dalpha[j * heads + hd] = dot_sum::<M>(&msg[o..o + hid], &hm[o..o + hid], &dacc);
                    axpy::<M>(&mut dmsg[o..o + hid], al, &dacc);
                    axpy::<M>(&mut dhm[o..o + hid], al, &dacc);
                }
            }
            // Softmax: dlogit_eh = α_eh (dα_eh − Σ_e' α_e'h dα_e'h).
            for hd in 0..heads {
                let mut dot = 0f32;
                for j in 0..ne {
                    dot = M::madd(alpha[j * heads + hd], dalpha[j * heads + hd], dot);
                }
                for j in 0..ne {
                    let k = j * heads + hd;
                    dalpha[k] = alpha[k] * (dalpha[k] - dot);
                }
            }
            // Attention: dpre = dlogit · a · LeakyReLU'(pre); da += dlogit · LeakyReLU(pre).
            let dhs_v = &mut dhs[v * f..(v + 1) * f];
            for (j, e) in (e0..e1).enumerate() {
                let t = g.tgt[e] as usize;
                let datt = &mut out.att[e * f..(e + 1) * f];
                let dht = &mut dhtm[t * 2 * f..t * 2 * f + f];
                let pre_e = &pre[j * f..(j + 1) * f];
                for hd in 0..heads {
                    let dl = dalpha[j * heads + hd];
                    let o = hd * hid;
                    attention_backward::<M>(
                        dl,
                        &pre_e[o..o + hid],
                        w.a,
                        &mut out.a,
                        &mut datt[o..o + hid],
                        &mut dhs_v[o..o + hid],
                        &mut dht[o..o + hid],
                    );
                }
            }
        }
        // Back through the projections: dH += dP Wᵀ, dW += Hᵀ dP (transposes as strides).
        let (hid_i, f_i) = (hid as isize, f as isize);
        mm_acc(
            (c_out, f, hid),
            (&dhs, f_i, 1),
            (w.w_s, 1, f_i),
            (&mut dh, hid_i, 1),
        );
        mm_acc(
            (c_in, 2 * f, hid),
            (&dhtm, 2 * f_i, 1),
            (w.w_tm, 1, 2 * f_i),
            (&mut dh, hid_i, 1),
        );
        mm_acc(
            (hid, c_out, f),
            (h, 1, hid_i),
            (&dhs, f_i, 1),
            (&mut out.w_s, f_i, 1),
        );
        mm_acc(
            (hid, c_in, 2 * f),
            (h, 1, hid_i),
            (&dhtm, 2 * f_i, 1),
            (&mut out.w_tm, 2 * f_i, 1),
        );
        std::mem::swap(&mut dh, &mut dh_next);
    }
    out.h0 = dh_next;
    out
}

/// The terms of the rounds that do not depend on the node states, from the initial states
/// `h0 [N, hidden]`, the edge embeddings `e [E, hidden]` and `w_c [hidden, 5F]` (blocks: `W_a`'s
/// edge, source-`h0` and target-`h0` rows, then `W_m`'s edge and target-`h0` rows):
/// `att = e W_ae + (h0 W_as0)[src] + (h0 W_at0)[tgt]`, `msg = e W_me + (h0 W_mt0)[tgt]`.
///
/// # Errors
/// [`Error::Invalid`] if a buffer has the wrong length or an edge end is out of range.
pub fn constants_forward(
    g: &Rounds<'_>,
    h0: &[f32],
    e: &[f32],
    w_c: &[f32],
) -> Result<(Vec<f32>, Vec<f32>)> {
    let (n, hid, f) = (g.n_nodes, g.hidden, g.heads * g.hidden);
    let ne = g.src.len();
    check_constants(g, h0, e, w_c)?;
    let (hid_i, f5) = (hid as isize, 5 * f as isize);
    let (mut att, mut msg) = (vec![0f32; ne * f], vec![0f32; ne * f]);
    mm_acc(
        (ne, hid, f),
        (e, hid_i, 1),
        (w_c, f5, 1),
        (&mut att, f as isize, 1),
    );
    mm_acc(
        (ne, hid, f),
        (e, hid_i, 1),
        (&w_c[3 * f..], f5, 1),
        (&mut msg, f as isize, 1),
    );
    // Node terms: [P_src | P_tgt] = h0 [W_as0 | W_at0], Q = h0 W_mt0.
    let mut p = vec![0f32; n * 2 * f];
    let mut q = vec![0f32; n * f];
    mm_acc(
        (n, hid, 2 * f),
        (h0, hid_i, 1),
        (&w_c[f..], f5, 1),
        (&mut p, 2 * f as isize, 1),
    );
    mm_acc(
        (n, hid, f),
        (h0, hid_i, 1),
        (&w_c[4 * f..], f5, 1),
        (&mut q, f as isize, 1),
    );
    for k in 0..ne {
        let (s, t) = (g.src[k] as usize, g.tgt[k] as usize);
        let (ps, pt, qt) = (
            &p[s * 2 * f..s * 2 * f + f],
            &p[t * 2 * f + f..(t + 1) * 2 * f],
            &q[t * f..(t + 1) * f],
        );
        for ((a, &x), &y) in att[k * f..(k + 1) * f].iter_mut().zip(ps).zip(pt) {
            *a += x + y;
        }
        for (m, &y) in msg[k * f..(k + 1) * f].iter_mut().zip(qt) {
            *m += y;
        }
    }
    Ok((att, msg))
}

/// Gradients of [`constants_forward`]'s inputs given those of its outputs: `(dh0, de, dw_c)`.
///
/// # Errors
/// [`Error::Invalid`] if a buffer has the wrong length or an edge end is out of range.
pub fn constants_backward(
    g: &Rounds<'_>,
    h0: &[f32],
    e: &[f32],
    w_c: &[f32],
    datt: &[f32],
    dmsg: &[f32],
) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>)> {
    let (n, hid, f) = (g.n_nodes, g.hidden, g.heads * g.hidden);
    let ne = g.src.len();
    check_constants(g, h0, e, w_c)?;
    if datt.len() != ne * f || dmsg.len() != ne * f {
        return Err(Error::invalid("datt", "expected [E, F] gradients"));
    }
    let (hid_i, f_i, f5) = (hid as isize, f as isize, 5 * f as isize);
    let mut dw = vec![0f32; hid * 5 * f];
    let mut de = vec![0f32; ne * hid];
    let mut dh0 = vec![0f32; n * hid];
    // Edge terms: dW_ae = eᵀ datt, dW_me = eᵀ dmsg, de = datt W_aeᵀ + dmsg W_meᵀ.
    mm_acc(
        (hid, ne, f),
        (e, 1, hid_i),
        (datt, f_i, 1),
        (&mut dw[..], f5, 1),
    );
    mm_acc(
        (hid, ne, f),
        (e, 1, hid_i),
        (dmsg, f_i, 1),
        (&mut dw[3 * f..], f5, 1),
    );
    mm_acc(
        (ne, f, hid),
        (datt, f_i, 1),
        (w_c, 1, f5),
        (&mut de, hid_i, 1),
    );
    mm_acc(
        (ne, f, hid),
        (dmsg, f_i, 1),
        (&w_c[3 * f..], 1, f5),
        (&mut de, hid_i, 1),
    );
    // Node terms: scatter the edge gradients to their ends, then through h0.
    let mut dp = vec![0f32; n * 2 * f];
    let mut dq = vec![0f32; n * f];
    for k in 0..ne {
        let (s, t) = (g.src[k] as usize, g.tgt[k] as usize);
        let (da, dm) = (&datt[k * f..(k + 1) * f], &dmsg[k * f..(k + 1) * f]);
        for (x, &y) in dp[s * 2 * f..s * 2 * f + f].iter_mut().zip(da) {
            *x += y;
        }
        for (x, &y) in dp[t * 2 * f + f..(t + 1) * 2 * f].iter_mut().zip(da) {
            *x += y;
        }
        for (x, &y) in dq[t * f..(t + 1) * f].iter_mut().zip(dm) {
            *x += y;
        }
    }
    mm_acc(
        (hid, n, 2 * f),
        (h0, 1, hid_i),
        (&dp, 2 * f_i, 1),
        (&mut dw[f..], f5, 1),
    );
    mm_acc(
        (hid, n, f),
        (h0, 1, hid_i),
        (&dq, f_i, 1),
        (&mut dw[4 * f..], f5, 1),
    );
    mm_acc(
        (n, 2 * f, hid),
        (&dp, 2 * f_i, 1),
        (&w_c[f..], 1, f5),
        (&mut dh0, hid_i, 1),
    );
    mm_acc(
        (n, f, hid),
        (&dq, f_i, 1),
        (&w_c[4 * f..], 1, f5),
        (&mut dh0, hid_i, 1),
    );
    Ok((dh0, de, dw))
}

fn check_constants(g: &Rounds<'_>, h0: &[f32], e: &[f32], w_c: &[f32]) -> Result<()> {
    let (n, hid, f) = (g.n_nodes, g.hidden, g.heads * g.hidden);
    let ne = g.src.len();
    for (name, got, want) in [
        ("h0", h0.len(), n * hid),
        ("e", e.len(), ne * hid),
        ("w_c", w_c.len(), hid * 5 * f),
    ] {
        if got != want {
            return Err(Error::invalid(
                name,
                format!("expected {want} entries, got {got}"),
            ));
        }
    }
    if g.tgt.len() != ne || g.src.iter().chain(g.tgt).any(|&x| x < 0 || x as usize >= n) {
        return Err(Error::invalid(
            "src",
            format!("edge ends must lie in 0..{n}"),
        ));
    }
    Ok(())
}

/// `<x + y, z>` in a fixed order (eight partial sums).
#[inline(always)]
fn dot_sum<M: Madd>(x: &[f32], y: &[f32], z: &[f32]) -> f32 {
    const L: usize = 8;
    let mut part = [0f32; L];
    for ((x, y), z) in x
        .chunks_exact(L)
        .zip(y.chunks_exact(L))
        .zip(z.chunks_exact(L))
    {
        for l in 0..L {
            part[l] = M::madd(x[l] + y[l], z[l], part[l]);
        }
    }
    let tail = x.len() / L * L;
    let mut s = 0f32;
    for d in tail..x.len() {
        s = M::madd(x[d] + y[d], z[d], s);
    }
    part.iter().sum::<f32>() + s
}

/// `y += a x`.
#[inline(always)]
fn axpy<M: Madd>(y: &mut [f32], a: f32, x: &[f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y = M::madd(a, x, *y);
    }
}

/// One head of one edge, backwards through `dl · a · LeakyReLU(pre)`.
#[inline(always)]
fn attention_backward<M: Madd>(
    dl: f32,
    pre: &[f32],
    a: &[f32],
    da: &mut [f32],
    datt: &mut [f32],
    dhs: &mut [f32],
    dht: &mut [f32],
) {
    let it = pre.iter().zip(a).zip(da.iter_mut()).zip(datt.iter_mut());
    for ((((&x, &a), da), datt), (dhs, dht)) in it.zip(dhs.iter_mut().zip(dht.iter_mut())) {
        let slope = if x > 0.0 { 1.0 } else { 0.2 };
        *da = M::madd(dl, x * slope, *da);
        let dp = dl * a * slope;
        *datt += dp;
        *dhs += dp;
        *dht += dp;
    }
}

/// `c[m, n] += a[m, k] @ b[k, n]` for strided views `(slice, row stride, column stride)`.
fn mm_acc(
    (m, k, n): (usize, usize, usize),
    (a, rsa, csa): (&[f32], isize, isize),
    (b, rsb, csb): (&[f32], isize, isize),
    (c, rsc, csc): (&mut [f32], isize, isize),
) {
    if m == 0 || n == 0 {
        return;
    }
    let last = |rows: usize, cols: usize, rs: isize, cs: isize| {
        (rows as isize - 1) * rs + (cols as isize - 1) * cs
    };
    if k > 0 {
        assert!(last(m, k, rsa, csa) < a.len() as isize && last(k, n, rsb, csb) < b.len() as isize);
    }
    assert!(last(m, n, rsc, csc) < c.len() as isize);
    // SAFETY: the asserts bound the largest offset of each (non-negative-stride) view.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa,
            csa,
            b.as_ptr(),
            rsb,
            csb,
            1.0,
            c.as_mut_ptr(),
            rsc,
            csc,
        );
    }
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

    /// Two nodes: 0 → {0, 1}, 1 → {1}; node 1 updated for one round, node 0 for two.
    #[test]
    fn gradient_matches_finite_differences() {
        let (hid, heads) = (4, 2);
        let f = hid * heads;
        let src = [0i64, 0, 1];
        let tgt = [0i64, 1, 1];
        let plan = [[2i64, 2, 3], [1, 2, 2]];
        let g = Rounds {
            n_nodes: 2,
            hidden: hid,
            heads,
            src: &src,
            tgt: &tgt,
            plan: &plan,
        };
        let mut seed = 3;
        let mut v = |n: usize| (0..n).map(|_| lcg(&mut seed)).collect::<Vec<f32>>();
        let (att, msg, ws, wtm, a, h0, d_out) = (
            v(3 * f),
            v(3 * f),
            v(hid * f),
            v(hid * 2 * f),
            v(hid),
            v(2 * hid),
            v(2 * hid),
        );
        let loss = |h0: &[f32], att: &[f32], ws: &[f32], a: &[f32]| -> f64 {
            let w = RoundWeights {
                att,
                msg: &msg,
                w_s: ws,
                w_tm: &wtm,
                a,
            };
            let s = rounds_forward(&g, h0, &w).unwrap().states;
            let last = &s[2 * 2 * hid..];
            last.iter()
                .zip(&d_out)
                .map(|(x, y)| f64::from(*x) * f64::from(*y))
                .sum()
        };
        let w = RoundWeights {
            att: &att,
            msg: &msg,
            w_s: &ws,
            w_tm: &wtm,
            a: &a,
        };
        let saved = rounds_forward(&g, &h0, &w).unwrap();
        let grads = rounds_backward(&g, (&saved.states, &saved.proj), &w, &d_out).unwrap();
        let eps = 1e-3f32;
        let check = |name: &str, base: &[f32], grad: &[f32], which: usize| {
            for i in 0..base.len() {
                let (mut up, mut dn) = (base.to_vec(), base.to_vec());
                up[i] += eps;
                dn[i] -= eps;
                let (lu, ld) = match which {
                    0 => (loss(&up, &att, &ws, &a), loss(&dn, &att, &ws, &a)),
                    1 => (loss(&h0, &up, &ws, &a), loss(&h0, &dn, &ws, &a)),
                    2 => (loss(&h0, &att, &up, &a), loss(&h0, &att, &dn, &a)),
                    _ => (loss(&h0, &att, &ws, &up), loss(&h0, &att, &ws, &dn)),
                };
                let fd = (lu - ld) / (2.0 * f64::from(eps));
                assert!(
                    (fd - f64::from(grad[i])).abs() < 2e-3,
                    "{name}[{i}]: finite difference {fd}, backward {}",
                    grad[i]
                );
            }
        };
        // The constant terms, by finite differences too.
        let e = v(3 * hid);
        let wc = v(hid * 5 * f);
        let (datt, dmsg) = (v(3 * f), v(3 * f));
        let lin = |h0: &[f32], e: &[f32], wc: &[f32]| -> f64 {
            let (att, msg) = constants_forward(&g, h0, e, wc).unwrap();
            let a: f64 = att
                .iter()
                .zip(&datt)
                .map(|(x, y)| f64::from(*x) * f64::from(*y))
                .sum();
            a + msg
                .iter()
                .zip(&dmsg)
                .map(|(x, y)| f64::from(*x) * f64::from(*y))
                .sum::<f64>()
        };
        let (gh0, ge, gw) = constants_backward(&g, &h0, &e, &wc, &datt, &dmsg).unwrap();
        for (which, base, grad) in [(0, &h0, &gh0), (1, &e, &ge), (2, &wc, &gw)] {
            for i in 0..base.len() {
                let (mut up, mut dn) = (base.clone(), base.clone());
                up[i] += eps;
                dn[i] -= eps;
                let (lu, ld) = match which {
                    0 => (lin(&up, &e, &wc), lin(&dn, &e, &wc)),
                    1 => (lin(&h0, &up, &wc), lin(&h0, &dn, &wc)),
                    _ => (lin(&h0, &e, &up), lin(&h0, &e, &dn)),
                };
                let fd = (lu - ld) / (2.0 * f64::from(eps));
                assert!(
                    (fd - f64::from(grad[i])).abs() < 2e-3,
                    "constants {which}[{i}]"
                );
            }
        }
        check("h0", &h0, &grads.h0, 0);
        check("att", &att, &grads.att, 1);
        check("w_s", &ws, &grads.w_s, 2);
        check("a", &a, &grads.a, 3);
    }
}
