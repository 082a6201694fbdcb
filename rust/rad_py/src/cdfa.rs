//! `rad_envs.CDFA`, `CDFABatch` and `_core.CDFASampler`: the binding of
//! [`rad_core::dfa::cdfa`].

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};

use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::basic::CompareOp;
use pyo3::exceptions::{PyIndexError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyList, PyTuple};
use rad_core::dfa::cdfa::{Cdfa, CdfaBatch, CdfaSampler, CdfaScratch, CdfaShape};
use rad_core::dfa::ops::DEFAULT_MAX_PRODUCT_STATES;
use rad_core::dfa::sampler::SampleScratch;
use rad_core::dfa::Dfa;
use rad_core::env::bound::{search_batch_with, BoundConfig, Outcome};
use rad_core::rng;

use crate::convert;
use crate::dfa::{interruptible_if, PyDfa};
use crate::error::ToPyResult;
use crate::sampler::{seed_of, PySampler};

/// Product searches whose full product could exceed this many states run without the GIL.
const DETACH_ABOVE: u128 = 1 << 12;

/// A count argument (a Python int, not a bool) that must lie in `lo..`, as `usize`.
fn count_arg(obj: &Bound<'_, PyAny>, name: &str, lo: i64) -> PyResult<usize> {
    count(convert::int(obj, name)?, name, lo)
}

/// [`count_arg`] of an optional argument.
fn opt_count(obj: Option<&Bound<'_, PyAny>>, name: &str, lo: i64) -> PyResult<Option<usize>> {
    obj.filter(|o| !o.is_none())
        .map(|o| count_arg(o, name, lo))
        .transpose()
}

/// A count that must lie in `lo..`, as `usize`.
fn count(value: i64, name: &str, lo: i64) -> PyResult<usize> {
    if value < lo {
        return Err(PyValueError::new_err(format!(
            "{name}: must be >= {lo}, got {value}"
        )));
    }
    usize::try_from(value)
        .map_err(|_| PyValueError::new_err(format!("{name}: {value} is too large")))
}

/// A conjunction of DFAs over one alphabet, kept as its conjuncts (never multiplied out).
///
/// ``CDFA(dfas, n_tokens=None)`` takes DFAs over one alphabet (``n_tokens`` is needed only for
/// an empty list, the conjunction that accepts everything). It is stored in canonical form:
/// every conjunct minimised, conjuncts accepting everything dropped, an empty-language conjunct
/// making the whole the rejecting task (one conjunct A⊥), duplicates removed, conjuncts in a
/// canonical order. ``==`` and ``hash`` compare canonical forms, so conjunctions that differ by
/// the order or by bisimilar copies of their conjuncts are equal.
///
/// Thread safety: immutable, safe to share; product searches on large conjunctions release
/// the GIL and stop on Ctrl-C.
#[pyclass(name = "CDFA", module = "rad_envs._core", frozen)]
pub struct PyCdfa {
    pub(crate) cdfa: Cdfa,
}

impl PyCdfa {
    /// Whether a product search on this conjunction might be long (run it without the GIL).
    fn large(&self) -> bool {
        self.cdfa
            .conjuncts()
            .iter()
            .try_fold(1u128, |acc, d| acc.checked_mul(d.n_states() as u128))
            .is_none_or(|n| n > DETACH_ABOVE)
    }

    fn and_with(&self, other: &Bound<'_, PyAny>) -> PyResult<Self> {
        let py = other.py();
        let mut conjuncts = self.cdfa.conjuncts().to_vec();
        let k = if let Ok(d) = other.cast::<PyDfa>() {
            let d = d.get().canon_py(py)?;
            conjuncts.push(d.clone());
            d.n_tokens()
        } else if let Ok(c) = other.cast::<PyCdfa>() {
            conjuncts.extend_from_slice(c.get().cdfa.conjuncts());
            c.get().cdfa.n_tokens()
        } else {
            return Err(PyTypeError::new_err(format!(
                "other: expected a DFA or a CDFA, got {}",
                convert::type_name(other)
            )));
        };
        if k != self.cdfa.n_tokens() {
            return Err(PyValueError::new_err(format!(
                "other: n_tokens differ ({} vs {k}); both need the same alphabet",
                self.cdfa.n_tokens()
            )));
        }
        Ok(Self {
            cdfa: Cdfa::from_canonical(self.cdfa.n_tokens(), conjuncts).py()?,
        })
    }
}

/// The canonical conjuncts of a Python iterable of DFAs.
fn conjuncts_of(py: Python<'_>, dfas: &Bound<'_, PyAny>) -> PyResult<Vec<Dfa>> {
    if dfas.cast::<PyDfa>().is_ok() {
        return Err(PyTypeError::new_err(
            "dfas: expected a sequence of DFAs, got one DFA (write CDFA([dfa]))",
        ));
    }
    let iter = dfas.try_iter().map_err(|_| {
        PyTypeError::new_err(format!(
            "dfas: expected a sequence of DFAs, got {}",
            convert::type_name(dfas)
        ))
    })?;
    let mut out = Vec::new();
    for (i, item) in iter.enumerate() {
        let item = item?;
        let d = item.cast::<PyDfa>().map_err(|_| {
            PyTypeError::new_err(format!(
                "dfas: item {i} is a {}, not a DFA",
                convert::type_name(&item)
            ))
        })?;
        out.push(d.get().canon_py(py)?.clone());
    }
    Ok(out)
}

#[pymethods]
impl PyCdfa {
    #[new]
    #[pyo3(signature = (dfas, n_tokens = None))]
    fn new(
        py: Python<'_>,
        dfas: &Bound<'_, PyAny>,
        n_tokens: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let conjuncts = conjuncts_of(py, dfas)?;
        let k = match (opt_count(n_tokens, "n_tokens", 1)?, conjuncts.first()) {
            (Some(k), _) => k,
            (None, Some(d)) => d.n_tokens(),
            (None, None) => {
                return Err(PyValueError::new_err(
                    "n_tokens: an empty conjunction needs n_tokens (it accepts every word)",
                ))
            }
        };
        Ok(Self {
            cdfa: Cdfa::from_canonical(k, conjuncts).py()?,
        })
    }

    /// The size of the alphabet.
    #[getter]
    fn n_tokens(&self) -> usize {
        self.cdfa.n_tokens()
    }

    /// The conjuncts, each a canonical DFA, in canonical order.
    #[getter]
    fn conjuncts(&self) -> Vec<PyDfa> {
        self.cdfa
            .conjuncts()
            .iter()
            .map(|d| PyDfa::canonical(d.clone()))
            .collect()
    }

    /// The number of conjuncts (0 for the conjunction accepting everything).
    #[getter]
    fn n_conjuncts(&self) -> usize {
        self.cdfa.n_conjuncts()
    }

    /// The largest number of states of a conjunct (1 when there is none).
    #[getter]
    fn max_states(&self) -> usize {
        self.cdfa.max_states()
    }

    fn __len__(&self) -> usize {
        self.cdfa.n_conjuncts()
    }

    /// The progression by a token or a word: every conjunct progressed, in canonical form.
    fn advance(&self, word: &Bound<'_, PyAny>) -> PyResult<Self> {
        let w = convert::word(word, "word")?;
        Ok(Self {
            cdfa: self.cdfa.advance(&w).py()?,
        })
    }

    /// Whether every conjunct accepts the word (a sequence of tokens).
    fn accepts(&self, word: &Bound<'_, PyAny>) -> PyResult<bool> {
        let w = convert::word(word, "word")?;
        self.cdfa.accepts(&w).py()
    }

    /// The task reward: +1 if the conjunction accepts everything, −1 if its language is empty
    /// (0 when ``binary``), else 0; ``ValueError`` if deciding emptiness needs more than
    /// ``max_states`` product states.
    #[pyo3(signature = (binary = false, max_states = None))]
    fn reward(
        &self,
        py: Python<'_>,
        binary: bool,
        max_states: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<i32> {
        let bound = opt_count(max_states, "max_states", 1)?.unwrap_or(DEFAULT_MAX_PRODUCT_STATES);
        interruptible_if(py, self.large(), |stop| {
            self.cdfa.reward_with(binary, bound, stop)
        })
    }

    /// Whether the conjunction accepts every word (it has no conjunct).
    fn is_accepting(&self) -> bool {
        self.cdfa.is_accepting()
    }

    /// Whether no word is accepted by every conjunct (bounded product search, see ``reward``).
    #[pyo3(signature = (max_states = None))]
    fn is_rejecting(
        &self,
        py: Python<'_>,
        max_states: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<bool> {
        let bound = opt_count(max_states, "max_states", 1)?.unwrap_or(DEFAULT_MAX_PRODUCT_STATES);
        interruptible_if(py, self.large(), |stop| {
            self.cdfa.is_empty_with(bound, stop)
        })
    }

    /// Whether a conjunct has an empty language (then the canonical form is the one conjunct
    /// A⊥).
    fn has_empty_conjunct(&self) -> bool {
        self.cdfa.has_empty_conjunct()
    }

    /// A shortest word accepted by exactly one of the two conjunctions' products, or ``None``
    /// if they accept the same language; among shortest words, the least in token order.
    /// Decided without building either product; ``ValueError`` if the search meets more than
    /// ``max_states`` joint states, or for another alphabet.
    #[pyo3(signature = (other, max_states = None))]
    fn shortest_distinguishing_word(
        &self,
        py: Python<'_>,
        other: PyRef<'_, PyCdfa>,
        max_states: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Py<PyAny>> {
        let bound = opt_count(max_states, "max_states", 1)?.unwrap_or(DEFAULT_MAX_PRODUCT_STATES);
        let large = self.large() || other.large();
        let (this, other) = (&self.cdfa, &other.cdfa);
        let w = interruptible_if(py, large, |stop| {
            this.shortest_distinguishing_word_with(other, bound, stop)
        })?;
        crate::dfa::word_list(py, w)
    }

    /// The product DFA (the conjunction multiplied out), in canonical form; ``ValueError`` past
    /// ``max_states`` reachable product states.
    #[pyo3(signature = (max_states = None))]
    fn to_dfa(&self, py: Python<'_>, max_states: Option<&Bound<'_, PyAny>>) -> PyResult<PyDfa> {
        let bound = opt_count(max_states, "max_states", 1)?.unwrap_or(DEFAULT_MAX_PRODUCT_STATES);
        let d = interruptible_if(py, self.large(), |stop| self.cdfa.to_dfa_with(bound, stop))?;
        Ok(PyDfa::canonical(d))
    }

    fn __and__(&self, other: &Bound<'_, PyAny>) -> PyResult<Self> {
        self.and_with(other)
    }

    /// `dfa & cdfa` (a conjunction is unordered).
    fn __rand__(&self, other: &Bound<'_, PyAny>) -> PyResult<Self> {
        self.and_with(other)
    }

    fn __richcmp__(&self, other: &Bound<'_, PyAny>, op: CompareOp) -> PyResult<Py<PyAny>> {
        let py = other.py();
        let Ok(other) = other.cast::<PyCdfa>() else {
            return Ok(py.NotImplemented());
        };
        let eq = self.cdfa == other.get().cdfa;
        Ok(match op {
            CompareOp::Eq => eq.into_pyobject(py)?.to_owned().into_any().unbind(),
            CompareOp::Ne => (!eq).into_pyobject(py)?.to_owned().into_any().unbind(),
            _ => py.NotImplemented(),
        })
    }

    fn __hash__(&self) -> u64 {
        let mut h = DefaultHasher::new();
        self.cdfa.hash(&mut h);
        h.finish()
    }

    fn __repr__(&self) -> String {
        let sizes: Vec<usize> = self.cdfa.conjuncts().iter().map(Dfa::n_states).collect();
        format!(
            "CDFA(n_tokens={}, n_conjuncts={}, conjunct_states={sizes:?})",
            self.cdfa.n_tokens(),
            self.cdfa.n_conjuncts()
        )
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let me = slf.get();
        let dfas = PyList::new(py, me.conjuncts())?;
        let args = PyTuple::new(
            py,
            [
                dfas.into_any(),
                me.cdfa.n_tokens().into_pyobject(py)?.into_any(),
            ],
        )?;
        Ok((py.get_type::<PyCdfa>().into_any(), args))
    }
}

/// A padded batch of conjunctions stepped in Rust: tables ``[batch, max_conjuncts, max_states,
/// n_tokens]`` and per-conjunction counts; unused conjunct slots hold the DFA accepting
/// everything.
#[pyclass(name = "CDFABatch", module = "rad_envs._core")]
pub struct PyCdfaBatch {
    inner: CdfaBatch,
    scratch: CdfaScratch,
}

impl PyCdfaBatch {
    fn with_shape(shape: CdfaShape) -> PyResult<Self> {
        Ok(Self {
            inner: CdfaBatch::new(shape).py()?,
            scratch: CdfaScratch::default(),
        })
    }

    fn index(&self, i: i64) -> PyResult<usize> {
        let n = self.inner.shape().batch as i64;
        let j = if i < 0 { i + n } else { i };
        if (0..n).contains(&j) {
            Ok(j as usize)
        } else {
            Err(PyIndexError::new_err(format!(
                "index: {i} is outside -{n}..{n}"
            )))
        }
    }
}

fn cdfa_arg<'a, 'py>(obj: &'a Bound<'py, PyAny>, name: &str) -> PyResult<&'a Bound<'py, PyCdfa>> {
    obj.cast::<PyCdfa>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a CDFA, got {}",
            convert::type_name(obj)
        ))
    })
}

#[pymethods]
impl PyCdfaBatch {
    #[new]
    fn new(
        batch: &Bound<'_, PyAny>,
        max_conjuncts: &Bound<'_, PyAny>,
        max_states: &Bound<'_, PyAny>,
        n_tokens: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        Self::with_shape(CdfaShape {
            batch: count_arg(batch, "batch", 0)?,
            max_conjuncts: count_arg(max_conjuncts, "max_conjuncts", 1)?,
            max_states: count_arg(max_states, "max_states", 1)?,
            n_tokens: count_arg(n_tokens, "n_tokens", 1)?,
        })
    }

    /// A batch holding ``cdfas`` (capacities default to the largest needed).
    #[staticmethod]
    #[pyo3(signature = (cdfas, max_conjuncts = None, max_states = None))]
    fn from_cdfas(
        cdfas: Vec<Bound<'_, PyAny>>,
        max_conjuncts: Option<&Bound<'_, PyAny>>,
        max_states: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let mut list = Vec::with_capacity(cdfas.len());
        for (i, c) in cdfas.iter().enumerate() {
            list.push(
                cdfa_arg(c, "cdfas")
                    .map_err(|_| PyTypeError::new_err(format!("cdfas: item {i} is not a CDFA")))?
                    .get()
                    .cdfa
                    .clone(),
            );
        }
        let first = list
            .first()
            .ok_or_else(|| PyValueError::new_err("cdfas: the list is empty"))?;
        let c = match opt_count(max_conjuncts, "max_conjuncts", 1)? {
            Some(c) => c,
            None => list.iter().map(Cdfa::n_conjuncts).max().unwrap_or(1).max(1),
        };
        let s = match opt_count(max_states, "max_states", 1)? {
            Some(s) => s,
            None => list.iter().map(Cdfa::max_states).max().unwrap_or(1),
        };
        let mut out = Self::with_shape(CdfaShape {
            batch: list.len(),
            max_conjuncts: c,
            max_states: s,
            n_tokens: first.n_tokens(),
        })?;
        for (b, cdfa) in list.iter().enumerate() {
            out.inner.set(b, cdfa).py()?;
        }
        Ok(out)
    }

    /// A batch holding copies of four arrays in its layout: ``transitions uint8 [B, C, S, K]``,
    /// ``accepting bool [B, C, S]``, ``n_states int64 [B, C]``, ``n_conjuncts int64 [B]``.
    ///
    /// Conjunction ``b`` uses its first ``n_conjuncts[b]`` rows, each valid in the
    /// :class:`~rad_envs.DFABatch` layout; the other rows must hold the DFA accepting
    /// everything as the layout pads it. Each conjunction is stored in canonical form (rows
    /// already canonical and in canonical order, as observations are, are kept as they are).
    #[staticmethod]
    fn from_arrays(
        py: Python<'_>,
        transitions: &Bound<'_, PyAny>,
        accepting: &Bound<'_, PyAny>,
        n_states: &Bound<'_, PyAny>,
        n_conjuncts: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let (t, dims) = convert::c_vec::<u8>(transitions, "transitions", &[None; 4])?;
        let shape = CdfaShape {
            batch: dims[0],
            max_conjuncts: dims[1],
            max_states: dims[2],
            n_tokens: dims[3],
        };
        shape.validate().py()?;
        let (b, c, s) = (Some(dims[0]), Some(dims[1]), Some(dims[2]));
        let (a, _) = convert::c_vec::<bool>(accepting, "accepting", &[b, c, s])?;
        let (n, _) = convert::c_vec::<i64>(n_states, "n_states", &[b, c])?;
        let (nc, _) = convert::c_vec::<i64>(n_conjuncts, "n_conjuncts", &[b])?;
        let inner = py
            .detach(|| CdfaBatch::from_arrays(shape, &t, &a, &n, &nc))
            .py()?;
        Ok(Self {
            inner,
            scratch: CdfaScratch::default(),
        })
    }

    /// ``(batch, max_conjuncts, max_states, n_tokens)``.
    #[getter]
    fn shape(&self) -> (usize, usize, usize, usize) {
        let s = self.inner.shape();
        (s.batch, s.max_conjuncts, s.max_states, s.n_tokens)
    }

    fn __len__(&self) -> usize {
        self.inner.shape().batch
    }

    /// A copy of the tables, ``uint8 [batch, max_conjuncts, max_states, n_tokens]``.
    #[getter]
    fn transitions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = self.inner.shape();
        let t = self.inner.buffers().0.to_vec().into_pyarray(py);
        Ok(
            t.reshape([s.batch, s.max_conjuncts, s.max_states, s.n_tokens])?
                .into_any(),
        )
    }

    /// A copy of the accepting masks, ``bool [batch, max_conjuncts, max_states]``.
    #[getter]
    fn accepting<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = self.inner.shape();
        let a = self.inner.buffers().1.to_vec().into_pyarray(py);
        Ok(a.reshape([s.batch, s.max_conjuncts, s.max_states])?
            .into_any())
    }

    /// A copy of the conjuncts' state counts, ``int64 [batch, max_conjuncts]`` (1 for unused
    /// slots).
    #[getter]
    fn n_states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = self.inner.shape();
        let n = self.inner.buffers().2.to_vec().into_pyarray(py);
        Ok(n.reshape([s.batch, s.max_conjuncts])?.into_any())
    }

    /// A copy of the conjunct counts, ``int64 [batch]``.
    #[getter]
    fn n_conjuncts<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.inner.buffers().3.to_vec().into_pyarray(py).into_any()
    }

    /// Conjunction ``i`` (negative indices count from the end).
    fn get(&self, i: i64) -> PyResult<PyCdfa> {
        Ok(PyCdfa {
            cdfa: self.inner.get(self.index(i)?).py()?,
        })
    }

    /// Conjunction ``i`` becomes ``cdfa``; ``ValueError`` if it does not fit the capacities.
    fn set(&mut self, i: i64, cdfa: &Bound<'_, PyAny>) -> PyResult<()> {
        let b = self.index(i)?;
        let c = cdfa_arg(cdfa, "cdfa")?;
        self.inner.set(b, &c.get().cdfa).py()
    }

    /// Progresses conjunction ``b`` by ``tokens[b]`` in place (negative: unchanged), without
    /// the GIL.
    fn advance(&mut self, py: Python<'_>, tokens: &Bound<'_, PyAny>) -> PyResult<()> {
        let tokens = convert::word(tokens, "tokens")?;
        let (inner, scratch) = (&mut self.inner, &mut self.scratch);
        py.detach(|| inner.advance(&tokens, scratch)).py()
    }

    /// The reward of every conjunction (see ``CDFA.reward``), ``int32 [batch]``, computed
    /// without the GIL.
    #[pyo3(signature = (binary = false, max_states = None))]
    fn rewards<'py>(
        &self,
        py: Python<'py>,
        binary: bool,
        max_states: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let bound = opt_count(max_states, "max_states", 1)?.unwrap_or(DEFAULT_MAX_PRODUCT_STATES);
        let mut out = vec![0i32; self.inner.shape().batch];
        py.detach(|| self.inner.rewards(binary, bound, &mut out))
            .py()?;
        Ok(out.into_pyarray(py).into_any())
    }

    /// The best end of the bisimulation game on each pair ``(self[b], right[b])`` within
    /// ``max_steps`` tokens: ``(solvable, only_negative)``, two ``bool [batch]`` arrays.
    ///
    /// ``solvable[b]``: some word ends game ``b`` with a positive reward; ``only_negative[b]``:
    /// none does, and some word ends it with a negative one. An exhaustive breadth-first search
    /// over the game's states (pairs of canonical conjunctions, progressed and rewarded as the
    /// game does, ``binary`` as its ``binary_reward``), pairs in parallel, without the GIL
    /// (Ctrl-C stops it). ``ValueError`` past ``max_states`` joint states of a pair or
    /// ``max_product_states`` product states of an emptiness test.
    #[pyo3(signature = (right, max_steps, binary = false, max_states = None,
        max_product_states = None))]
    fn game_bound<'py>(
        &self,
        py: Python<'py>,
        right: &Bound<'_, PyAny>,
        max_steps: &Bound<'_, PyAny>,
        binary: bool,
        max_states: Option<&Bound<'_, PyAny>>,
        max_product_states: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let right = right.cast::<PyCdfaBatch>().map_err(|_| {
            PyTypeError::new_err(format!(
                "right: expected a CDFABatch, got {}",
                convert::type_name(right)
            ))
        })?;
        let right = right.borrow();
        let mut cfg = BoundConfig::new(count_arg(max_steps, "max_steps", 0)?);
        cfg.binary_reward = binary;
        if let Some(s) = opt_count(max_states, "max_states", 1)? {
            cfg.max_states = s;
        }
        if let Some(s) = opt_count(max_product_states, "max_product_states", 1)? {
            cfg.max_product_states = s;
        }
        let (l, r) = (&self.inner, &right.inner);
        let outcomes = interruptible_if(py, true, |stop| search_batch_with(l, r, &cfg, stop))?;
        let solvable: Vec<bool> = outcomes.iter().map(|&o| o == Outcome::Positive).collect();
        let negative: Vec<bool> = outcomes
            .iter()
            .map(|&o| o == Outcome::OnlyNegative)
            .collect();
        Ok((
            solvable.into_pyarray(py).into_any(),
            negative.into_pyarray(py).into_any(),
        ))
    }
}

/// A seeded source of canonical conjunctions (use the classes of ``rad_envs.compositional``).
#[pyclass(name = "CDFASampler", module = "rad_envs._core", frozen)]
pub struct PyCdfaSampler {
    pub(crate) inner: CdfaSampler,
}

#[pymethods]
impl PyCdfaSampler {
    #[new]
    #[pyo3(signature = (conjunct, min_conjuncts, max_conjuncts, p, max_product_states))]
    fn new(
        conjunct: &Bound<'_, PyAny>,
        min_conjuncts: &Bound<'_, PyAny>,
        max_conjuncts: &Bound<'_, PyAny>,
        p: Option<f64>,
        max_product_states: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let conjunct = conjunct.cast::<PySampler>().map_err(|_| {
            PyTypeError::new_err(format!(
                "conjunct: expected a Sampler, got {}",
                convert::type_name(conjunct)
            ))
        })?;
        let inner = CdfaSampler {
            conjunct: conjunct.get().inner.clone(),
            min_conjuncts: count_arg(min_conjuncts, "min_conjuncts", 1)?,
            max_conjuncts: count_arg(max_conjuncts, "max_conjuncts", 1)?,
            p,
            max_product_states: count_arg(max_product_states, "max_product_states", 1)?,
        };
        inner.validate().py()?;
        Ok(Self { inner })
    }

    /// Size of the alphabet.
    #[getter]
    fn n_tokens(&self) -> usize {
        self.inner.n_tokens()
    }

    /// The largest number of states of a conjunct.
    #[getter]
    fn max_states(&self) -> usize {
        self.inner.max_states()
    }

    /// The largest number of conjuncts drawn.
    #[getter]
    fn max_conjuncts(&self) -> usize {
        self.inner.max_conjuncts
    }

    /// One conjunction drawn from stream 0 of ``seed``.
    fn sample(&self, py: Python<'_>, seed: &Bound<'_, PyAny>) -> PyResult<PyCdfa> {
        let seed = seed_of(seed)?;
        let cdfa = py
            .detach(|| {
                self.inner
                    .sample(&mut rng::stream(seed, 0), &mut SampleScratch::default())
            })
            .py()?;
        Ok(PyCdfa { cdfa })
    }

    /// ``n`` conjunctions, conjunction ``b`` from stream ``offset + b`` of ``seed``.
    #[pyo3(signature = (n, seed, max_conjuncts = None, max_states = None, offset = 0))]
    fn sample_batch(
        &self,
        py: Python<'_>,
        n: &Bound<'_, PyAny>,
        seed: &Bound<'_, PyAny>,
        max_conjuncts: Option<&Bound<'_, PyAny>>,
        max_states: Option<&Bound<'_, PyAny>>,
        offset: u64,
    ) -> PyResult<PyCdfaBatch> {
        let seed = seed_of(seed)?;
        let shape = CdfaShape {
            batch: count_arg(n, "n", 0)?,
            max_conjuncts: opt_count(max_conjuncts, "max_conjuncts", 1)?
                .unwrap_or(self.inner.max_conjuncts),
            max_states: opt_count(max_states, "max_states", 1)?.unwrap_or(self.inner.max_states()),
            n_tokens: self.inner.n_tokens(),
        };
        let mut out = PyCdfaBatch::with_shape(shape)?;
        let batch = &mut out.inner;
        py.detach(|| batch.sample(&self.inner, seed, offset)).py()?;
        Ok(out)
    }
}
