"""The RAD encoder: a GATv2 graph network mapping a DFA to a 32-d embedding (paper §3.3).

:class:`RadEncoder` is the architecture of the authors' JAX ``EncoderModule``
(``rad-dfa/rad-embeddings``), in torch and batched over padded DFA graphs:

- a DFA of ``n`` states is a graph with one node per state (features: initial, accepting,
  rejecting, other) and one edge per (source, target) pair joined by a transition, with edge
  features ``[h_src, tokens, h_tgt]`` (the source's and target's node features around the
  multi-hot vector of tokens leading from source to target, dfax ``to_graph``);
- ``h0 = W_h x``; ``n`` rounds of one shared GATv2 layer on ``[h ‖ h0]``, with the edge features
  inside both the attention ``a·LeakyReLU(W_a [h_v ‖ e_vu ‖ h_u])`` and the message
  ``W_m [e_vu ‖ h_u]``, 4 heads summed, then ``tanh``. As in the authors' code, a state attends
  over the targets of its outgoing transitions (``N⁻¹`` of the paper with edges reversed), so
  information flows from accepting and rejecting states back to the initial state; a DFA with
  ``n`` states gets exactly ``n`` rounds;
- the embedding is ``W_g h`` at the initial state.

With ``and_node=True`` the encoder embeds conjunctions of DFAs (:class:`~rad_envs.CDFA`) as
the cDFA graph does (``docs/encoder.md#the-and-node``): every conjunct runs its own rounds as
above, then one more round of the same layer updates an AND node whose edges lead to the
conjuncts' initial states (the AND node's features: two learnt vectors, its initial state and
its term in its edges' features), and the embedding is ``W_g h`` at the AND node. A single DFA
is the conjunction of one.

The batched forward pass packs the states of all DFAs into one node list (padding states are
never touched: no transition leads to them) and their outgoing edges into one edge list, with
three exact shortcuts: a state at BFS distance ``d`` from the initial state only influences the
embedding in the first ``rounds − d`` rounds, so only those are computed (nodes sorted that way
make every round a prefix); non-initial accepting and rejecting sinks evolve identically in every
DFA, so each kind is one shared node; identical DFAs of a batch are embedded once. There is no
Python loop over DFAs.

Three implementations compute the same function (to float32 rounding):

- without gradients, the Rust kernel ``rad_envs._core.Encoder`` (``rad_core::encoder``);
- with gradients, torch for the features, readout and weight layout, and one autograd function
  whose forward and backward run in Rust (``rad_core::encoder::train``);
- ``backend="torch"``: plain torch throughout, the reference the others are tested against.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from rad_envs import CDFA, DFA, CDFABatch, DFABatch, _core
from rad_envs._extras import require
from rad_envs.embedding.encoder import (  # noqa: F401 (re-exported for the trainers)
    AND_WEIGHTS,
    DEFAULT,
    DEFAULT_TOKENS,
    HEAD_WEIGHTS,
    NODE_FEATURES,
    SHIPPED,
    SYMMETRIC_HEAD_WEIGHT,
    TASK_KEYS,
    EncoderConfig,
    check_weights,
    conjunction_rows,
    embed_conjunctions,
    embedding_bound,
    is_conjunction,
    keep_columns,
    make_kernel,
    no_encoder_message,
    row_keys,
    shipped_path,
    task_arrays,
    task_batch,
    weight_schema,
)

#: The logit of a masked token (finite, so entropies and log-probabilities stay finite; its
#: probability is exactly 0 in float32).
NOOP_LOGIT = -1e9
#: float32 machine epsilon, the ``eps`` of the JAX ``distance`` (``jnp.finfo(jnp.float32).eps``).
EPS = float(np.finfo(np.float32).eps)


class GATv2Conv(nn.Module):
    """The shared message-passing layer (JAX ``GATv2Conv``): weights ``W_a``, ``W_m``, ``a``."""

    def __init__(self, in_dim: int, edge_dim: int, out_dim: int, n_heads: int) -> None:
        super().__init__()
        self.in_dim, self.edge_dim, self.out_dim, self.n_heads = in_dim, edge_dim, out_dim, n_heads
        self.W_a = nn.Linear(2 * in_dim + edge_dim, n_heads * out_dim, bias=False)
        self.W_m = nn.Linear(edge_dim + in_dim, n_heads * out_dim, bias=False)
        self.a = nn.Linear(out_dim, 1, bias=False)


class AndNode(nn.Module):
    """The AND node's weights: its initial state ``h0`` and its term ``edge`` in the features of
    the edges that leave it (the AND column of ``linear_h`` and of ``linear_e``'s source block).
    """  # noqa: D205

    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.h0 = nn.Parameter(torch.zeros(hidden))
        self.edge = nn.Parameter(torch.zeros(hidden))


class RadEncoder(nn.Module):
    """GATv2 DFA encoder with the bisimulation game's policy head.

    Args:
        n_tokens: size of the DFAs' alphabet (edge features are ``n_tokens + 8`` wide).
        encoder_dim: embedding size (32 in the paper); node states are twice as wide.
        n_heads: attention heads (summed).
        max_rounds: cap on message-passing rounds; ``None`` (default) runs ``n`` rounds for an
            ``n``-state DFA. The JAX encoder jitted with ``max_size=10`` caps at 10.
        and_node: an AND node, so that conjunctions (:class:`~rad_envs.CDFA`,
            :class:`~rad_envs.CDFABatch`) are embedded too, each read out at its AND node and
            a single DFA as the conjunction of one. Without it (the JAX architecture, and the
            shipped ``rad-12``) a DFA is read out at its initial state and only conjunctions of
            at most one conjunct are accepted. :meth:`with_and_node` adds one.
        symmetric_head: the game head gets a term linear in ``left + right`` beside the
            authors' term linear in ``left − right`` (initialised to zero, so the policy starts
            as the authors'). The authors' head is antisymmetric: swapping the two DFAs negates
            its pair-dependent part, so a token that ends the game in a tie (both DFAs
            rejecting, or both accepting) scores at least its bias in one of the two orders.
            The term changes the game's policy only, never the embeddings;
            :meth:`with_symmetric_head` adds one.

    Calling the encoder on a :class:`~rad_envs.DFA`, a sequence of them, a
    :class:`~rad_envs.DFABatch`, or a task observation (a dict or TensorDict with
    ``transitions``/``accepting``/``n_states``, any leading shape) returns embeddings of shape
    ``[B, encoder_dim]`` (or ``[*lead, encoder_dim]``). Rows must be in canonical form, as every
    rad_envs sampler and environment emits them; then bisimilar DFAs get identical embeddings.

    Thread safety: inference (without gradients, e.g. under ``torch.inference_mode``) may run
    from several threads at once while the weights stay fixed; training, or changing the
    weights while another thread embeds, is not thread-safe (as for any ``nn.Module``).

    Examples:
        >>> from rad_envs import RADSampler
        >>> enc = RadEncoder.pretrained()
        >>> pair = RADSampler().sample_batch(2, seed=0)
        >>> z = enc(pair)
        >>> z.shape
        torch.Size([2, 32])
        >>> float(enc.distance(z[0], z[0]))
        0.0
    """

    def __init__(
        self,
        n_tokens: int = 10,
        encoder_dim: int = 32,
        n_heads: int = 4,
        max_rounds: int | None = None,
        and_node: bool = False,
        symmetric_head: bool = False,
    ) -> None:
        super().__init__()
        for name, v in (("n_tokens", n_tokens), ("encoder_dim", encoder_dim), ("n_heads", n_heads)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected a positive int, got {v!r}")
        if max_rounds is not None and (not isinstance(max_rounds, int) or max_rounds < 1):
            raise ValueError(f"max_rounds: expected None or a positive int, got {max_rounds!r}")
        self.config = EncoderConfig(
            n_tokens, encoder_dim, n_heads, max_rounds, bool(and_node), bool(symmetric_head)
        )
        hidden = self.config.hidden_dim
        self.linear_h = nn.Linear(NODE_FEATURES, hidden, bias=False)
        self.linear_e = nn.Linear(n_tokens + 2 * NODE_FEATURES, hidden, bias=False)
        self.gatv2 = GATv2Conv(2 * hidden, hidden, hidden, n_heads)
        self.g_embed = nn.Linear(hidden, encoder_dim, bias=False)
        self.and_node = AndNode(hidden) if and_node else None
        self.policy_head = nn.Linear(encoder_dim, n_tokens)
        self.policy_head_sym = (
            nn.Linear(encoder_dim, n_tokens, bias=False) if symmetric_head else None
        )
        #: Most distinct DFAs embedded in one pass (larger batches are split: on CPU, the
        #: working set of a few hundred DFAs stays in cache).
        self.chunk_size = 512
        #: ``"auto"``/``"rust"``: without gradients the Rust inference kernel; with gradients the
        #: rounds run in Rust too (a custom autograd function), the rest in torch. ``"torch"``:
        #: plain torch throughout (the reference; the results agree to float32 rounding).
        self.backend = "auto"
        self._kernel_cache: tuple | None = None
        self.reset_parameters()

    # ----------------------------------------------------------------------------- properties

    @property
    def n_tokens(self) -> int:
        """Alphabet size the encoder was built for."""
        return self.config.n_tokens

    @property
    def encoder_dim(self) -> int:
        """Embedding size."""
        return self.config.encoder_dim

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Flax's default initialisation: LeCun-normal kernels, the policy head orthogonal(0.01)
        (its symmetric term zero)."""  # noqa: D205, D209
        with torch.no_grad():
            for m in (self.linear_h, self.linear_e, self.gatv2.W_a, self.gatv2.W_m, self.gatv2.a):
                _lecun_normal_(m.weight, generator)
            _lecun_normal_(self.g_embed.weight, generator)
            _orthogonal_(self.policy_head.weight, 0.01, generator)
            self.policy_head.bias.zero_()
            if self.policy_head_sym is not None:
                self.policy_head_sym.weight.zero_()
            if self.and_node is not None:
                self._reset_and_node(generator)

    def _reset_and_node(self, generator: torch.Generator | None) -> None:
        # As if the AND column were a fifth input of linear_h and of linear_e's source block.
        with torch.no_grad():
            node = self.and_node
            for p, fan_in in ((node.h0, NODE_FEATURES + 1), (node.edge, self.n_tokens + 9)):
                _lecun_normal_(p, generator, fan_in)

    def with_and_node(self, generator: torch.Generator | None = None) -> RadEncoder:
        """A copy of this encoder with an AND node, freshly initialised (the start of
        pretraining on conjunctions from a single-DFA encoder such as ``rad-12``).

        The copy keeps this encoder's mode and ``requires_grad`` (a frozen encoder gives a
        frozen copy).
        """  # noqa: D205
        if self.and_node is not None:
            raise ValueError("and_node: the encoder already has an AND node")
        out = RadEncoder(**asdict(replace(self.config, and_node=True)))
        out._reset_and_node(generator)
        return self._into(out, AND_WEIGHTS)

    def with_symmetric_head(self) -> RadEncoder:
        """A copy of this encoder whose game head has a symmetric term (zero, so the copy plays
        as this encoder does until it is trained; see ``symmetric_head``).

        The copy keeps this encoder's mode and ``requires_grad``.
        """  # noqa: D205
        if self.policy_head_sym is not None:
            raise ValueError("symmetric_head: the encoder's head already has a symmetric term")
        out = RadEncoder(**asdict(replace(self.config, symmetric_head=True)))
        return self._into(out, (SYMMETRIC_HEAD_WEIGHT,))

    def without_symmetric_head(self) -> RadEncoder:
        """A copy of this encoder with the authors' game head alone (its symmetric term
        dropped), as it played before :meth:`with_symmetric_head`; the embeddings are the same.

        The copy keeps this encoder's mode and ``requires_grad``.
        """  # noqa: D205
        if self.policy_head_sym is None:
            raise ValueError("symmetric_head: the encoder's head has no symmetric term")
        return self._into(RadEncoder(**asdict(replace(self.config, symmetric_head=False))), ())

    def _into(self, out: RadEncoder, new: tuple[str, ...]) -> RadEncoder:
        # out: this encoder's architecture plus the weights named in new (initialised there),
        # less any of this encoder's weights that out lacks
        keep = out.state_dict().keys()
        state = {k: v.detach().clone() for k, v in self.state_dict().items() if k in keep}
        state.update({k: v for k, v in out.state_dict().items() if k in new})
        out.load_state_dict(state)
        out.metadata = dict(getattr(self, "metadata", {}))
        # A frozen encoder (pretrained()) gives a frozen copy; unfreeze it to train it.
        trainable = any(p.requires_grad for p in self.parameters())
        return out.requires_grad_(trainable).train(self.training)

    def encoder_parameters(self) -> list[nn.Parameter]:
        """Parameters of the encoder proper (everything but the policy head)."""
        head = {id(p) for p in self.head_parameters()}
        return [p for p in self.parameters() if id(p) not in head]

    def head_parameters(self) -> list[nn.Parameter]:
        """Parameters of the game's policy head (its symmetric term included)."""
        sym = [] if self.policy_head_sym is None else list(self.policy_head_sym.parameters())
        return list(self.policy_head.parameters()) + sym

    # -------------------------------------------------------------------------------- forward

    def forward(self, dfas: Any) -> Tensor:
        """Embeddings of ``dfas`` (see the class docstring for the accepted inputs)."""
        batch, lead = self._as_batch(dfas)
        z = self.embed_batch(batch)
        return z.reshape(*lead, self.encoder_dim)

    def embed_batch(self, batch: DFABatch | CDFABatch, dedup: bool = True) -> Tensor:
        """Embeddings ``[B, encoder_dim]`` of the canonical rows of a :class:`DFABatch`.

        Identical rows are embedded once (so they get bitwise-identical embeddings); pass
        ``dedup=False`` when the rows are known to be distinct. Without
        autograd (``torch.no_grad``/``inference_mode``, or frozen weights) the Rust kernel
        ``rad_envs._core.Encoder`` computes them; otherwise torch does, in chunks of at most
        :attr:`chunk_size` distinct DFAs of similar size. A :class:`~rad_envs.CDFABatch` gives
        the embeddings ``[G, encoder_dim]`` of its conjunctions (:meth:`embed_conjunctions`).
        """
        if isinstance(batch, CDFABatch):
            return self.embed_conjunctions(batch, dedup)
        if batch.n_tokens != self.n_tokens:
            raise ValueError(
                f"transitions: the DFAs have {batch.n_tokens} tokens, the encoder was built for "
                f"{self.n_tokens}"
            )
        w = self.linear_h.weight
        B = batch.batch_size
        if B == 0:
            return torch.zeros(0, self.encoder_dim, dtype=w.dtype, device=w.device)
        t, a, n = batch.transitions, batch.accepting, batch.n_states
        if dedup:
            keys = row_keys(t, a, n)
            _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
            inverse = inverse.reshape(-1)
        else:
            first = inverse = np.arange(B)
        if self._use_kernel():
            z = self._kernel().embed(t[first], a[first], n[first])
            return torch.from_numpy(z[inverse])
        return self._by_chunks(t, a, n, first, inverse, self.embed_features)

    def embed_conjunctions(self, batch: CDFABatch, dedup: bool = True) -> Tensor:
        """Embeddings ``[G, encoder_dim]`` of the conjunctions of a :class:`~rad_envs.CDFABatch`.

        Each is read out at its AND node; a conjunction with no conjunct (it accepts
        everything) as the conjunction of the one-state accepting DFA, its canonical
        equivalent. Without an AND node only conjunctions of at most one conjunct are accepted
        (embedded as that DFA). Identical conjunctions are embedded once (``dedup``).

        Raises:
            ValueError: a conjunction of several conjuncts and no AND node, or an alphabet
                other than the encoder's.
        """
        if self._use_kernel():
            z = embed_conjunctions(self._kernel(), batch, self.n_tokens, dedup)
            return torch.from_numpy(z)
        G, K = len(batch), batch.shape[3]
        if K != self.n_tokens:
            raise ValueError(
                f"transitions: the conjunctions have {K} tokens, the encoder was built for "
                f"{self.n_tokens}"
            )
        if self.and_node is None and bool((batch.n_conjuncts > 1).any()):
            g = int(np.argmax(batch.n_conjuncts > 1))
            raise ValueError(
                f"n_conjuncts: conjunction {g} has {int(batch.n_conjuncts[g])} conjuncts and "
                "this encoder has no AND node (it embeds single DFAs only)"
            )
        t, a, n, group = conjunction_rows(batch)
        if self.and_node is None:
            return self.embed_batch(DFABatch(t, a, n), dedup=dedup)
        w = self.linear_h.weight
        if G == 0:
            return torch.zeros(0, self.encoder_dim, dtype=w.dtype, device=w.device)
        if dedup:
            _, first, inverse = np.unique(row_keys(t, a, n), return_index=True, return_inverse=True)
            inverse = inverse.reshape(-1)
        else:
            first = inverse = np.arange(len(n))
        hid = self.config.hidden_dim
        states = self._by_chunks(
            t, a, n, first, inverse, lambda *f: torch.cat(self._init_states(*f), 1)
        )
        h, nf = states[:, :hid], states[:, hid:]
        z = self._and_round(h, nf, torch.from_numpy(group).to(w.device), G)
        return self.g_embed(z)

    def _by_chunks(self, t, a, n, first, inverse, fn) -> Tensor:
        """``fn`` of the features of the distinct rows ``first``, spread back by ``inverse``."""
        w = self.linear_h.weight
        # Distinct rows, largest first: chunks of similar sizes need fewer rounds.
        by_size = np.argsort(-n[first], kind="stable")
        order = first[by_size]
        rank = np.empty(len(first), np.int64)
        rank[by_size] = np.arange(len(first))
        parts = []
        for i in range(0, len(order), self.chunk_size):
            idx = order[i : i + self.chunk_size]
            nf, et, em = _core.batch_featurize(t[idx], a[idx], n[idx])
            parts.append(
                fn(
                    torch.from_numpy(nf).to(w.device),
                    torch.from_numpy(et).to(w.device),
                    torch.from_numpy(em).to(w.device),
                    torch.from_numpy(n[idx]).to(w.device),
                )
            )
        z = parts[0] if len(parts) == 1 else torch.cat(parts)
        return z[torch.from_numpy(rank[inverse]).to(w.device)]

    def embed_numpy(self, batch: DFABatch | CDFABatch, dedup: bool = True) -> np.ndarray:
        """:meth:`embed_batch` without gradients, as ``float32`` numpy on the CPU.

        The interface of :class:`rad_envs.embedding.EmbeddingCache` (with CPU float32 weights
        it runs the Rust kernel, as :class:`rad_envs.embedding.Encoder` does).
        """
        with torch.inference_mode():
            z = self.embed_batch(batch, dedup=dedup)
        return z.to(torch.float32).cpu().numpy()

    @property
    def bound(self) -> np.ndarray:
        """``float32 [encoder_dim]`` bounds on the embeddings' absolute values."""
        return embedding_bound(self.g_embed.weight.detach().cpu().numpy())

    def _params(self) -> list[Tensor]:
        g = self.gatv2
        node = [] if self.and_node is None else [self.and_node.h0, self.and_node.edge]
        return [
            self.linear_h.weight,
            self.linear_e.weight,
            g.W_a.weight,
            g.W_m.weight,
            g.a.weight,
            self.g_embed.weight,
            *node,
        ]

    def _use_kernel(self) -> bool:
        if self.backend == "torch":
            return False
        params = self._params()
        ok = all(p.device.type == "cpu" and p.dtype == torch.float32 for p in params)
        if self.backend == "rust":
            if not ok:
                raise ValueError("backend: the Rust kernel needs float32 weights on the CPU")
            return True
        needs_grad = torch.is_grad_enabled() and any(p.requires_grad for p in params)
        return ok and not needs_grad

    def fingerprint(self) -> tuple:
        """A key that changes whenever the encoder's weights do.

        Besides storage and version counter it holds each weight's sum: a collector's worker
        process sees weights written into shared memory by the trainer without a version bump.
        """
        with torch.no_grad():
            return tuple(
                (p.data_ptr(), p._version, float(p.double().sum())) for p in self._params()
            )

    def _kernel(self) -> _core.Encoder:
        """The Rust inference kernel for the current weights (rebuilt when they change)."""
        params = self._params()
        key = self.fingerprint()
        if self._kernel_cache is None or self._kernel_cache[0] != key:
            kernel = make_kernel(self.config, [p.detach().numpy() for p in params])
            self._kernel_cache = (key, kernel)
        return self._kernel_cache[1]

    def embed_features(
        self, node_features: Tensor, edge_tokens: Tensor, edge_mask: Tensor, n_states: Tensor
    ) -> Tensor:
        """Embeddings from dense graph features (the layout of :meth:`DFABatch.featurize`).

        Args:
            node_features: ``float [B, S, 4]``.
            edge_tokens: ``float [B, S, S, K]``, the tokens leading from each source to target.
            edge_mask: ``bool [B, S, S]``, where an edge exists.
            n_states: ``int64 [B]``; states ``n_states[b]..S-1`` of row ``b`` are padding.

        Returns:
            ``float32 [B, encoder_dim]``: with an AND node, each DFA as the conjunction of one.
        """
        w = self.linear_h.weight
        B = node_features.shape[0]
        if B == 0:
            return torch.zeros(0, self.encoder_dim, dtype=w.dtype, device=w.device)
        h, nf = self._init_states(node_features, edge_tokens, edge_mask, n_states)
        if self.and_node is not None:
            h = self._and_round(h, nf, torch.arange(B, device=h.device), B)
        return self.g_embed(h)

    def _init_states(
        self, node_features: Tensor, edge_tokens: Tensor, edge_mask: Tensor, n_states: Tensor
    ) -> tuple[Tensor, Tensor]:
        """The initial states' node states after the rounds ``[B, hidden]`` and features."""
        w = self.linear_h.weight
        graph = _pack(node_features, edge_tokens, edge_mask, n_states, self.config.max_rounds)
        nf = graph.node_features.to(w.dtype)
        ef = graph.edge_features.to(w.dtype)
        h = self._message_passing(self.linear_h(nf), self.linear_e(ef), graph)
        return h[graph.readout], nf[graph.readout]

    def _and_round(self, h: Tensor, nf: Tensor, group: Tensor, n_groups: int) -> Tensor:
        """The AND node's round: node states ``[G, hidden]`` of the AND nodes of ``n_groups``
        conjunctions, conjunct ``i`` (initial state ``h[i]``, features ``nf[i]``) in conjunction
        ``group[i]``.
        """  # noqa: D205
        cfg, conv, node = self.config, self.gatv2, self.and_node
        H, hid, R = cfg.n_heads, cfg.hidden_dim, len(h)
        # The edge AND -> initial state: the AND column as source, no token, the target's
        # features (the layout [h_src, tokens, h_tgt] of linear_e's inputs).
        e = node.edge + nf @ self.linear_e.weight[:, NODE_FEATURES + cfg.n_tokens :].T
        x_and = torch.cat([node.h0, node.h0]).expand(R, -1)  # [h ‖ h0]: h = h0 in its round
        x = torch.cat([h, self.linear_h(nf)], 1)
        pre = conv.W_a(torch.cat([x_and, e, x], 1))
        logits = torch.nn.functional.leaky_relu(pre, 0.2).view(R, H, hid) @ conv.a.weight[0]
        shift = logits.detach().new_full((n_groups, H), -math.inf)
        shift = shift.scatter_reduce(0, group[:, None].expand(-1, H), logits.detach(), "amax")
        ex = torch.exp(logits - shift[group])
        alpha = ex / ex.new_zeros(n_groups, H).index_add(0, group, ex)[group]
        m = conv.W_m(torch.cat([e, x], 1)).view(R, H, hid)
        msg = (m * alpha[..., None]).sum(1)
        return torch.tanh(msg.new_zeros(n_groups, hid).index_add(0, group, msg))

    def _message_passing(self, h0: Tensor, e: Tensor, g: _Graph) -> Tensor:
        cfg, conv = self.config, self.gatv2
        H, hid = cfg.n_heads, cfg.hidden_dim
        xd = 2 * hid  # x = [h ‖ h0]
        Wa, Wm = conv.W_a.weight, conv.W_m.weight  # [H*hid, x|e|x], [H*hid, e|x]
        Wa_src, Wa_e, Wa_tgt = Wa[:, :xd], Wa[:, xd : xd + hid], Wa[:, xd + hid :]
        Wm_e, Wm_tgt = Wm[:, :hid], Wm[:, hid:]
        # Per round only h changes: W [h ‖ h0] = W_h h + W_0 h0, so the h0 and edge terms are
        # folded into per-edge constants once.
        F = H * hid
        if self.backend != "torch" and h0.device.type == "cpu" and h0.dtype == torch.float32:
            # The whole message passing (and its backward) in Rust; torch differentiates the
            # features, the readout and the weight layout.
            W_c = torch.cat(
                [Wa_e, Wa_src[:, hid:], Wa_tgt[:, hid:], Wm_e, Wm_tgt[:, hid:]], dim=0
            ).T.contiguous()  # [hid, 5F]
            W_s = Wa_src[:, :hid].T.contiguous()  # [hid, F]
            W_tm = torch.cat([Wa_tgt[:, :hid], Wm_tgt[:, :hid]]).T.contiguous()  # [hid, 2F]
            return _Rounds.apply(h0, e, W_s, W_tm, W_c, conv.a.weight[0], g, H)
        src, tgt = g.src, g.tgt
        sel = torch.index_select
        W0 = torch.cat([Wa_src[:, hid:], Wa_tgt[:, hid:], Wm_tgt[:, hid:]]).T  # [hid, 3F]
        p0 = h0 @ W0
        att_c = (e @ Wa_e.T).add_(sel(p0[:, :F], 0, src)).add_(sel(p0[:, F : 2 * F], 0, tgt))
        msg_c = (e @ Wm_e.T).add_(sel(p0[:, 2 * F :], 0, tgt))
        W_s = Wa_src[:, :hid].T.contiguous()  # [hid, F]
        W_tm = torch.cat([Wa_tgt[:, :hid], Wm_tgt[:, :hid]]).T.contiguous()  # [hid, 2F]
        a = conv.a.weight[0]  # [hid], shared by the heads
        edge_counts = [n_e for _, _, n_e in g.rounds]
        att_p, msg_p = _Prefixes(att_c, edge_counts), _Prefixes(msg_c, edge_counts)
        h = h0
        for c_out, c_in, n_e in g.rounds:
            s, t = src[:n_e], tgt[:n_e]
            ht, hm = (h[:c_in] @ W_tm).split(F, dim=1)
            pre = sel(h[:c_out] @ W_s, 0, s).add_(att_p[n_e]).add_(sel(ht, 0, t))
            logits = torch.nn.functional.leaky_relu_(pre, 0.2).view(n_e, H, hid) @ a  # [n_e, H]
            # Softmax over each source's outgoing edges; the shift is only for range safety.
            shift = logits.detach().new_full((c_out, H), -math.inf)
            shift = shift.scatter_reduce(0, s[:, None].expand(-1, H), logits.detach(), "amax")
            ex = torch.exp(logits - sel(shift, 0, s))
            den = ex.new_zeros(c_out, H).index_add(0, s, ex)
            alpha = ex / sel(den, 0, s)
            m = sel(hm, 0, t).add_(msg_p[n_e]).view(n_e, H, hid)
            msg = (m * alpha[..., None]).sum(1)
            new = torch.tanh(msg.new_zeros(c_out, hid).index_add(0, s, msg))
            h = new if c_out == h.shape[0] else torch.cat([new, h[c_out:]], dim=0)
        return h

    # ---------------------------------------------------------------------- the bisim game

    @staticmethod
    def distance(left: Tensor, right: Tensor) -> Tensor:
        """Paper eq. 2: ``‖l/‖l‖ − r/‖r‖‖₂`` over the last dim, norms ``sqrt(Σx² + eps)``.

        ``eps`` is float32's epsilon, as in the JAX ``distance``; unlike it, no ``eps`` is added
        inside the outer norm, so identical embeddings give exactly 0 (use :meth:`value` where
        a gradient at 0 is needed).
        """
        d = _normalize(left) - _normalize(right)
        return torch.sqrt((d * d).sum(-1))

    @staticmethod
    def value(left: Tensor, right: Tensor) -> Tensor:
        """The game's value, exactly the JAX ``distance``: eq. 2 with ``eps`` in every norm.

        Differentiable everywhere (it is at least ``sqrt(eps) ≈ 3.5e-4``); the critic in PPO.
        """
        d = _normalize(left) - _normalize(right)
        return torch.sqrt((d * d).sum(-1) + EPS)

    def logits(self, left: Tensor, right: Tensor, noop: Tensor | None = None) -> Tensor:
        """The game policy's logits: the linear head on ``left − right`` embeddings.

        With ``symmetric_head``, plus the symmetric term's on ``left + right``. ``noop`` (bool
        ``[..., n_tokens]``, from :func:`noop_tokens`) masks the tokens that change neither DFA:
        their logit becomes ``NOOP_LOGIT``, so they are never chosen.
        """
        out = self.policy_head(left - right)
        if self.policy_head_sym is not None:
            out = out + self.policy_head_sym(left + right)
        if noop is not None:
            out = out.masked_fill(noop.to(out.device), NOOP_LOGIT)
        return out

    def greedy_action(self, left: Any, right: Any) -> Tensor:
        """The greedy move (a token, ``int64 [B]``) of the bisimulation game on DFA pairs.

        ``left`` and ``right`` are anything :meth:`forward` accepts, or embeddings (float
        tensors whose last dim is ``encoder_dim``).
        """
        zl, zr = self._embedding(left), self._embedding(right)
        return self.logits(zl, zr).argmax(-1)

    def _embedding(self, x: Any) -> Tensor:
        if isinstance(x, Tensor) and x.is_floating_point() and x.shape[-1:] == (self.encoder_dim,):
            return x
        return self(x)

    # ------------------------------------------------------------------------------ inputs

    def _as_batch(self, x: Any) -> tuple[DFABatch | CDFABatch, tuple[int, ...]]:
        if _is_mapping(x):
            t, a, n, lead = task_arrays(x, self.n_tokens)
            return DFABatch(t, a, n), lead
        if isinstance(x, Sequence | DFABatch | CDFABatch | DFA | CDFA) and not isinstance(
            x, str | bytes
        ):
            batch = task_batch(x, self.n_tokens)
            return batch, (len(batch),)
        raise TypeError(
            "dfas: expected a DFA, a CDFA, a sequence of them, a DFABatch, a CDFABatch or a "
            f"task observation (transitions/accepting/n_states), got {type(x).__name__}"
        )

    # ------------------------------------------------------------------------- checkpoints

    def save(self, path: str | os.PathLike, metadata: Mapping[str, Any] | None = None) -> None:
        """Writes ``path`` (safetensors weights) and ``path`` with suffix ``.json`` (config).

        ``metadata`` (JSON-serialisable) is stored in the JSON file under ``"metadata"``.
        """
        save_file = require("safetensors.torch", "torchrl", "RadEncoder.save").save_file

        path = os.fspath(path)
        tensors = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        save_file(tensors, path)
        info = {"config": asdict(self.config), "metadata": dict(metadata or {})}
        with open(_json_path(path), "w") as f:
            json.dump(info, f, indent=2, sort_keys=True)
            f.write("\n")

    @classmethod
    def load(cls, path: str | os.PathLike) -> RadEncoder:
        """An encoder saved by :meth:`save` (``path``: the ``.safetensors`` file)."""
        load_file = require("safetensors.torch", "torchrl", "RadEncoder.load").load_file

        path = os.fspath(path)
        with open(_json_path(path)) as f:
            info = json.load(f)
        enc = cls(**info["config"])
        state = load_file(path)
        # The schema the numpy Encoder checks too: shapes, float dtypes, finite values.
        check_weights(enc.config, state, required=tuple(weight_schema(enc.config)))
        enc.load_state_dict(state)
        enc.metadata = info.get("metadata", {})
        return enc

    @classmethod
    def pretrained(cls, name: str | None = None, n_tokens: int | None = None) -> RadEncoder:
        """A shipped encoder (frozen, in eval mode), for DFAs over ``n_tokens`` tokens.

        Args:
            name: one of :data:`SHIPPED` (default :data:`DEFAULT`).
            n_tokens: the alphabet size of the DFAs to embed (default 10, the alphabet of
                ``RadBisim-v0``, ``RadToken-v0`` and buttons-and-rooms). An encoder over more
                tokens is :meth:`restricted` to ``n_tokens``.

        The shipped encoders (files in ``rad_envs/data``; each JSON's ``metadata`` records the
        command, the training time and the final return; figures in ``benchmarks/README.md``):

        - ``rad-12`` (the default; 12 tokens, sha256 ``15d737cc0ce2e3e7``): the paper's recipe
          with seed 1 for 500k steps (``rad-envs pretrain --steps 500000 --seed 1 --output
          rad_10``), widened to 12 tokens and trained 245,760 more steps on a mixture of every
          task class up to 20 states by

          ``rad-envs pretrain --steps 250000 --seed 12 --n-tokens 12 --init rad_10/rad_encoder.safetensors --sampler rad*2,rad_uniform:3-20,reach:2-10,reach:11-20*0.5,reach_avoid:3-10,parity:3-9,parity:11-19*0.5,reach_avoid_redemption:3-9,reach_avoid_redemption:11-19*0.5 --max-episode-steps 40 --lr 5e-4 --output rad_12 --no-progress``

          Greedy solve rate over 10 tokens with the no-op mask (``rad-envs evaluate-encoder
          --policy masked``, 10,000 pairs per class): RAD 94.93%, Reach 95.50%, ReachAvoid
          97.95%, Parity 84.10%, ReachAvoidRedemption 86.60%, RAD 11-20 86.70% (97.9%, 100.0%,
          98.1%, 84.3%, 86.6%, 86.8% of the best possible).
        - ``rad-12-and`` (12 tokens, sha256 ``6bb164425f620ce1``): ``rad-12`` with an AND node,
          for conjunction tasks (:class:`~rad_envs.CDFA`; the default encoder has no AND node),
          trained 245,760 steps on conjunction games of at most 2 conjuncts of ``rad-12``'s
          mixture by

          ``rad-envs pretrain --steps 245760 --seed 13 --n-tokens 12 --init rad_envs/data/rad_12.safetensors --and-node --max-conjuncts 2 --sampler rad*2,rad_uniform:3-20,reach:2-10,reach:11-20*0.5,reach_avoid:3-10,parity:3-9,parity:11-19*0.5,reach_avoid_redemption:3-9,reach_avoid_redemption:11-19*0.5 --max-episode-steps 40 --lr 5e-4 --output enc/rad_and_246k --no-progress``

          Its game head then gained a symmetric term ``U = 0.25 W`` (``symmetric_head``;
          the embeddings are the trained file's, sha256 ``d803b607c0231fbd``, bit for bit),
          the scalar chosen on validation pairs by

          ``python benchmarks/calibrate_head.py --encoder rad-12-and --seed 7 --pairs 1000 --alpha 0 0.05 0.1 0.15 0.2 0.25 0.3 0.35 --output rad_12_and.safetensors``

          Greedy solve rate over 10 tokens with the acyclic player (``--policy acyclic``), as
          a share of the best possible: on single DFAs (2,000 pairs per class) RAD 96.3%,
          Reach 93.0%, ReachAvoid 99.2%, Parity 97.5%, ReachAvoidRedemption 97.0%, RAD 11-20
          92.7%, behind ``rad-12`` on four classes, which is why it is not the default; on
          conjunctions (1,000 pairs per compositional class) cRAD 96.9%, cReach 96.4%,
          cReachAvoid 93.0%, cParity 97.6%, cReachAvoidRedemption 97.8%.
        - ``rad-paper`` (10 tokens, sha256 ``81ac5e33b1361f38``): the paper's recipe, kept for
          comparisons with the authors' results: the bisimulation game over ``RADSampler()``
          pairs (up to 10 states, ternary reward, the JAX anchor's PPO hyperparameters),
          trained from the repository root by ``rad-envs pretrain --steps 1000000 --seed 0
          --output rad_envs/data --no-progress`` (its learning curve is kept in
          ``benchmarks/pretrain/``). Greedy solve rate (plain head, 10,000 pairs per class):
          RAD 88.42%, Reach 63.04%, ReachAvoid 97.07%, Parity 59.98%, ReachAvoidRedemption
          60.36%, RAD 11-20 59.54%.

        Raises:
            ValueError: an unknown name, or an alphabet larger than the encoder's (the
                message names the ``rad-envs pretrain`` command that trains one).
        """  # noqa: E501
        name = DEFAULT if name is None else name
        enc = cls.load(shipped_path(name))
        k = DEFAULT_TOKENS if n_tokens is None else int(n_tokens)
        if k > enc.n_tokens:
            raise ValueError(no_encoder_message(k))
        if k < enc.n_tokens:
            meta = enc.metadata
            enc = enc.restricted(k)
            enc.metadata = meta
        enc.name = name
        return enc.requires_grad_(False).eval()

    def restricted(self, n_tokens: int) -> RadEncoder:
        """This encoder for DFAs over its first ``n_tokens`` tokens (a copy).

        A DFA over ``k`` tokens is embedded as if tokens ``k..K-1`` did not exist: their
        columns of the edge features would be zero, which is the same as dropping those input
        columns of ``linear_e``, and their rows of the policy head. The embedding is still a
        function of the canonical DFA, so bisimilar DFAs keep identical embeddings.
        """
        c = self.config
        if isinstance(n_tokens, bool) or not isinstance(n_tokens, int) or n_tokens < 1:
            raise ValueError(f"n_tokens: expected a positive int, got {n_tokens!r}")
        if n_tokens > c.n_tokens:
            raise ValueError(f"n_tokens: the encoder reads {c.n_tokens} tokens, got {n_tokens}")
        out = RadEncoder(**asdict(replace(c, n_tokens=n_tokens)))
        state = {k: v.detach().clone() for k, v in self.state_dict().items()}
        w = state["linear_e.weight"]  # [hidden, 4 + K + 4]: [h_src, tokens, h_tgt]
        state["linear_e.weight"] = w[:, keep_columns(c, n_tokens)].contiguous()
        for name in (*HEAD_WEIGHTS, SYMMETRIC_HEAD_WEIGHT):
            if name in state:  # a row per token
                state[name] = state[name][:n_tokens].contiguous()
        out.load_state_dict(state)
        return out

    @classmethod
    def from_jax_msgpack(cls, path: str | os.PathLike, max_rounds: int | None = None) -> RadEncoder:
        """Loads the authors' JAX weights (a ``rad-embeddings`` ``.msgpack`` checkpoint).

        Reads the flax msgpack format without JAX. Accepts the full ``ActorCritic`` tree
        (``params/encoder`` + ``params/policy_head``) or an encoder tree alone.
        """
        from rad_envs.torchrl._flax import load_flax_msgpack

        tree = load_flax_msgpack(os.fspath(path))
        tree = tree.get("params", tree)
        enc_tree = tree.get("encoder", tree)
        head = tree.get("policy_head")
        k_e = enc_tree["linear_e"]["kernel"]
        k_g = enc_tree["g_embed"]["kernel"]
        n_heads = enc_tree["gatv2"]["W_m"]["kernel"].shape[1] // k_g.shape[0]
        enc = cls(
            n_tokens=k_e.shape[0] - 2 * NODE_FEATURES,
            encoder_dim=k_g.shape[1],
            n_heads=n_heads,
            max_rounds=max_rounds,
        )
        weights = {
            "linear_h.weight": enc_tree["linear_h"]["kernel"],
            "linear_e.weight": k_e,
            "gatv2.W_a.weight": enc_tree["gatv2"]["W_a"]["kernel"],
            "gatv2.W_m.weight": enc_tree["gatv2"]["W_m"]["kernel"],
            "gatv2.a.weight": enc_tree["gatv2"]["a"]["kernel"],
            "g_embed.weight": k_g,
        }
        state = {k: torch.from_numpy(np.ascontiguousarray(v.T)) for k, v in weights.items()}
        if head is not None:
            state["policy_head.weight"] = torch.from_numpy(np.ascontiguousarray(head["kernel"].T))
            state["policy_head.bias"] = torch.from_numpy(np.ascontiguousarray(head["bias"]))
        else:
            own = enc.state_dict()
            state["policy_head.weight"] = own["policy_head.weight"]
            state["policy_head.bias"] = own["policy_head.bias"]
        enc.load_state_dict(state)
        return enc

    def extra_repr(self) -> str:  # noqa: D102
        c = self.config
        return (
            f"n_tokens={c.n_tokens}, encoder_dim={c.encoder_dim}, n_heads={c.n_heads}, "
            f"max_rounds={c.max_rounds}, and_node={c.and_node}, symmetric_head={c.symmetric_head}"
        )


class _Rounds(torch.autograd.Function):
    """The message passing of a batch (the state-independent terms and the rounds) as one
    autograd function, forward and backward in Rust (``rad_envs._core.train_forward`` /
    ``train_backward``); the states of every round and their projections are kept.
    """  # noqa: D205

    @staticmethod
    def forward(ctx, h0, e, w_s, w_tm, w_c, a, graph, heads):  # noqa: D102
        arrays = [t.detach().contiguous().numpy() for t in (h0, e, w_s, w_tm, w_c, a)]
        plan = np.asarray(graph.rounds, dtype=np.int64).reshape(-1, 3)
        src, tgt = graph.src.numpy(), graph.tgt.numpy()
        saved = _core.train_forward(*arrays, src, tgt, plan, heads)
        ctx.rust = (saved, arrays, src, tgt, plan, heads)
        return torch.from_numpy(saved[0][-1].copy())

    @staticmethod
    def backward(ctx, d_out):  # noqa: D102
        saved, arrays, src, tgt, plan, heads = ctx.rust
        del ctx.rust
        grads = _core.train_backward(
            *saved, *arrays, src, tgt, plan, heads, d_out.contiguous().numpy()
        )
        return (*(torch.from_numpy(x) for x in grads), None, None)


@dataclass
class _Graph:
    """A batch of DFA graphs packed for message passing.

    Nodes are sorted by ``L`` (descending), the number of rounds in which a state can still
    influence its DFA's embedding: ``rounds − BFS distance from the initial state``. Edges are
    sorted by source. ``rounds[r] = (c_out, c_in, n_e)``: round ``r`` updates the first
    ``c_out`` nodes from the first ``c_in`` (their edges' targets) over the first ``n_e`` edges.
    """

    node_features: Tensor  # [N, 4]
    edge_features: Tensor  # [E, K + 8]: [h_src, tokens, h_tgt]
    src: Tensor  # [E]
    tgt: Tensor  # [E]
    readout: Tensor  # [B] node of each DFA's initial state
    rounds: list[tuple[int, int, int]]


_BITS = torch.tensor([1, 2, 4, 8])


class _Prefixes:
    """The prefixes ``x[:n]`` of a tensor, for the per-round edge counts ``n``.

    Under autograd, slicing makes every prefix's gradient a zero-filled tensor of the full size;
    here ``x`` is split once into bands between consecutive counts and a prefix is the
    concatenation of its bands, so gradients stay the size of what was used.
    """

    def __init__(self, x: Tensor, counts: list[int]) -> None:
        self.x = x
        self.grad = x.requires_grad and torch.is_grad_enabled()
        if self.grad:
            self.cuts = sorted({0, len(x), *counts})
            self.bands = x.split([b - a for a, b in zip(self.cuts, self.cuts[1:], strict=False)])

    def __getitem__(self, n: int) -> Tensor:
        if n == len(self.x):
            return self.x
        if not self.grad:
            return self.x[:n]
        k = self.cuts.index(n)
        return self.bands[0] if k == 1 else torch.cat(self.bands[:k])


def _bfs_distance(edge_mask: Tensor) -> Tensor:
    # Distance from state 0 along edges; S (never reached) for padding states.
    B, S = edge_mask.shape[:2]
    adj = edge_mask.to(torch.float32)
    dist = torch.full((B, S), S, dtype=torch.int64)
    frontier = torch.zeros(B, S, dtype=torch.bool)
    frontier[:, 0] = True
    seen = frontier.clone()
    for k in range(S):
        dist.masked_fill_(frontier, k)
        frontier = (torch.bmm(frontier.to(adj.dtype)[:, None, :], adj)[:, 0] > 0) & ~seen
        if not bool(frontier.any()):
            break
        seen |= frontier
    return dist


def _pack(
    node_features: Tensor,
    edge_tokens: Tensor,
    edge_mask: Tensor,
    n_states: Tensor,
    max_rounds: int | None,
) -> _Graph:
    B, S = node_features.shape[:2]
    K = edge_tokens.shape[-1]
    n = n_states.to(torch.int64)
    rounds = n if max_rounds is None else n.clamp(max=max_rounds)
    r_max = int(rounds.max())
    # h of state p after the last round depends on states at distance <= rounds - 1 - r at
    # round r, so p only needs the first L = rounds - dist(p) rounds (the rest cannot reach
    # the readout). Sorting nodes by L makes the nodes of every round a prefix.
    L = (rounds[:, None] - _bfs_distance(edge_mask)).clamp(min=0)
    state = torch.arange(S)[None, :]
    valid = state < n[:, None]
    # A sink (one edge: a self-loop carrying every token) evolves the same way in every DFA:
    # its update reads only its own features, so all non-initial sinks with the same features
    # share one node, updated every round.
    is_sink = valid & (state > 0) & (edge_mask.sum(-1) == 1) & edge_mask.diagonal(0, 1, 2)
    code = (node_features > 0.5).to(torch.int64) @ _BITS
    codes = torch.unique(code[is_sink])  # sorted
    C = len(codes)
    node_b, node_p = (valid & ~is_sink).nonzero(as_tuple=True)
    Lf = L[node_b, node_p]
    order = torch.argsort(Lf, descending=True, stable=True)
    node_b, node_p, Lf = node_b[order], node_p[order], Lf[order]
    index = torch.full((B, S), -1, dtype=torch.int64)
    index[node_b, node_p] = C + torch.arange(len(node_b))
    index[is_sink] = torch.searchsorted(codes, code[is_sink])
    src_local, q = edge_mask[node_b, node_p].nonzero(as_tuple=True)
    shared = torch.arange(C)
    src = torch.cat([shared, C + src_local])
    tgt = torch.cat([shared, index[node_b[src_local], q]])
    nf_shared = ((codes[:, None] & _BITS) > 0).to(node_features.dtype)
    nf = torch.cat([nf_shared, node_features[node_b, node_p]])
    tok = torch.cat(
        [
            torch.ones(C, K, dtype=nf.dtype),
            edge_tokens[node_b[src_local], node_p[src_local], q].to(nf.dtype),
        ]
    )
    ef = torch.cat([nf[src], tok, nf[tgt]], dim=-1)
    L_all = torch.cat([torch.full((C,), r_max), Lf])
    r = torch.arange(r_max)[:, None]
    c_out = (L_all[None, :] > r).sum(1)
    c_in = (L_all[None, :] >= r).sum(1)
    n_e = torch.searchsorted(src, c_out)
    plan = list(zip(c_out.tolist(), c_in.tolist(), n_e.tolist(), strict=True))
    return _Graph(nf, ef, src, tgt, index[:, 0], plan)


def noop_tokens(left: Any, right: Any) -> np.ndarray:
    """``bool [B, K]``: the tokens that leave both canonical tasks of each pair unchanged.

    ``left`` and ``right`` are task observations: DFAs (``transitions [B, S, K]``) or
    conjunctions (``transitions [B, C, S, K]`` with ``n_conjuncts``). A token is a no-op iff it
    leaves every DFA of both sides (every conjunct, padding rows included: they are one-state
    self-loops) at its initial state. Such a move gives the same game state back (the initial
    state is 0 in canonical form, so it is a self-loop there on every side), so it can never
    help, and a deterministic (greedy) player that picks it once repeats it forever. An
    undecided pair always has a token that is not a no-op: were every initial state a sink,
    each side would have ended the game (a non-accepting sink rejects; a conjunction whose
    conjuncts all sit at sinks is decided too).
    """
    conj = is_conjunction(left)
    tl = np.asarray(left["transitions"])
    tr = np.asarray(right["transitions"])
    return stays(tl, conj) & stays(tr, conj)


def stays(transitions: Any, conjunctions: bool = False) -> Any:
    """``[..., K]``: whether each token leaves the task at its initial state (state 0).

    ``transitions`` is a numpy array or a tensor, ``[..., S, K]`` for DFAs or ``[..., C, S, K]``
    for conjunctions (then: every conjunct stays).
    """
    at_start = transitions[..., 0, :] == 0
    return at_start.all(-2) if conjunctions else at_start


def _normalize(x: Tensor) -> Tensor:
    return x / torch.sqrt((x * x).sum(-1, keepdim=True) + EPS)


def _json_path(path: str) -> str:
    root, _ = os.path.splitext(path)
    return root + ".json"


def _is_mapping(x: Any) -> bool:
    if isinstance(x, Mapping):
        return True
    try:
        from tensordict import TensorDictBase
    except ImportError:  # pragma: no cover - tensordict comes with torchrl
        return False
    return isinstance(x, TensorDictBase)


def _lecun_normal_(w: Tensor, generator: torch.Generator | None, fan_in: int | None = None) -> None:
    # flax's default kernel init: variance 1/fan_in, truncated at ±2σ (std corrected).
    fan_in = w.shape[1] if fan_in is None else fan_in
    std = math.sqrt(1.0 / fan_in) / 0.87962566103423978
    nn.init.trunc_normal_(w, 0.0, std, -2 * std, 2 * std, generator=generator)


def _orthogonal_(w: Tensor, gain: float, generator: torch.Generator | None) -> None:
    nn.init.orthogonal_(w, gain=gain, generator=generator)
