//! `rad_envs.DFA`: the binding of [`rad_core::dfa::Dfa`].

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::sync::OnceLock;

use numpy::IntoPyArray;
use numpy::PyArrayMethods;
use pyo3::basic::CompareOp;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use rad_core::dfa::minimize::{never, Interrupt};
use rad_core::dfa::ops::{self, BoolOp, DEFAULT_MAX_PRODUCT_STATES};
use rad_core::dfa::Dfa;

use crate::convert::{self, readonly};
use crate::error::ToPyResult;

/// A total DFA over the tokens ``0..n_tokens-1``, the task representation of rad_envs.
///
/// ``DFA(transitions, accepting, start=0, *, sink_accepting=False)`` takes an integer table of
/// shape ``[n_states, n_tokens]`` (``transitions[q, a]`` is the state reached from ``q`` on
/// token ``a``), a boolean mask ``accepting`` of length ``n_states`` and the initial state.
/// Accepting states must be sinks (the paper's assumption: once a task is accepted, nothing
/// undoes it); ``sink_accepting=True`` makes them so instead of raising.
///
/// ``==`` and ``hash`` follow bisimilarity (language equivalence): two DFAs are equal iff their
/// canonical minimal forms (``minimize()``) are identical. DFAs are immutable; every operation
/// returns a new one, in canonical form.
///
/// Thread safety: immutable, safe to share between threads; minimising and combining large
/// DFAs release the GIL and stop on Ctrl-C (``KeyboardInterrupt``).
#[pyclass(name = "DFA", module = "rad_envs._core", frozen)]
pub struct PyDfa {
    pub(crate) dfa: Dfa,
    /// The canonical form, when `dfa` is not known to be canonical already.
    canon: OnceLock<Dfa>,
    is_canon: bool,
}

impl PyDfa {
    /// Wraps a DFA known to be in canonical form.
    pub fn canonical(dfa: Dfa) -> Self {
        Self {
            dfa,
            canon: OnceLock::new(),
            is_canon: true,
        }
    }

    /// Wraps any DFA.
    pub fn raw(dfa: Dfa) -> Self {
        Self {
            dfa,
            canon: OnceLock::new(),
            is_canon: false,
        }
    }

    /// The canonical form (computed once; large DFAs without the GIL).
    pub fn canon(&self) -> &Dfa {
        if self.is_canon {
            return &self.dfa;
        }
        self.canon.get_or_init(|| {
            if detach(&self.dfa) {
                Python::attach(|py| py.detach(|| self.dfa.minimize()))
            } else {
                self.dfa.minimize()
            }
        })
    }

    /// [`PyDfa::canon`], interruptible by Ctrl-C on large DFAs (`KeyboardInterrupt`).
    pub fn canon_py(&self, py: Python<'_>) -> PyResult<&Dfa> {
        if self.is_canon {
            return Ok(&self.dfa);
        }
        if let Some(c) = self.canon.get() {
            return Ok(c);
        }
        let c = interruptible(py, &self.dfa, |d, stop| d.minimize_with(stop))?;
        // Another thread may have won the race; both results are equal.
        Ok(self.canon.get_or_init(|| c))
    }

    fn combine(&self, other: &Bound<'_, PyAny>, op: BoolOp, max_states: usize) -> PyResult<Self> {
        let other = other.cast::<PyDfa>().map_err(|_| {
            PyTypeError::new_err(format!(
                "other: expected a DFA, got {}",
                convert::type_name(other)
            ))
        })?;
        let py = other.py();
        let (l, r) = (self.canon_py(py)?, other.get().canon_py(py)?);
        let d = interruptible(py, l, |l, stop| {
            ops::product_with(l, r, op, max_states, stop)
        })?;
        Ok(Self::canonical(d))
    }

    /// A binary operator: the product with a DFA, NotImplemented for anything else.
    fn operator(&self, other: &Bound<'_, PyAny>, op: BoolOp) -> PyResult<Py<PyAny>> {
        let py = other.py();
        if other.cast::<PyDfa>().is_err() {
            return Ok(py.NotImplemented());
        }
        let d = self.combine(other, op, DEFAULT_MAX_PRODUCT_STATES)?;
        Ok(Py::new(py, d)?.into_any())
    }
}

/// DFAs with more transitions than this are minimised and combined without the GIL.
const DETACH_ABOVE: usize = 1 << 12;

fn detach(d: &Dfa) -> bool {
    d.transitions().len() > DETACH_ABOVE
}

/// Runs `work` on `d`, without the GIL when `d` is large; `work` gets an interrupt callback
/// that re-acquires the GIL to run pending signal handlers, so Ctrl-C stops it with
/// `KeyboardInterrupt` (docs/guarantees.md#interrupts).
fn interruptible<T: Send>(
    py: Python<'_>,
    d: &Dfa,
    work: impl FnOnce(&Dfa, Interrupt<'_>) -> rad_core::Result<T> + Send,
) -> PyResult<T> {
    interruptible_if(py, detach(d), |stop| work(d, stop))
}

/// [`interruptible`] for any work: without the GIL (and stopped by Ctrl-C) when `release`.
pub fn interruptible_if<T: Send>(
    py: Python<'_>,
    release: bool,
    work: impl FnOnce(Interrupt<'_>) -> rad_core::Result<T> + Send,
) -> PyResult<T> {
    if !release {
        return work(&mut never()).py();
    }
    let mut raised: Option<PyErr> = None;
    let result = py.detach(|| {
        let mut stop = || {
            Python::attach(|py| match py.check_signals() {
                Ok(()) => false,
                Err(e) => {
                    raised = Some(e);
                    true
                }
            })
        };
        work(&mut stop)
    });
    match (result, raised) {
        (Err(rad_core::Error::Interrupted), Some(e)) => Err(e),
        (result, _) => result.py(),
    }
}

/// Validates and builds a DFA from Python inputs.
pub fn build(
    transitions: &Bound<'_, PyAny>,
    accepting: &Bound<'_, PyAny>,
    start: &Bound<'_, PyAny>,
    sink_accepting: bool,
    require_sinks: bool,
) -> PyResult<Dfa> {
    let (t, shape) = convert::int_array(transitions, "transitions")?;
    if shape.len() != 2 {
        return Err(PyValueError::new_err(format!(
            "transitions: expected a 2-D table [n_states, n_tokens], got shape {shape:?}"
        )));
    }
    let (n, k) = (shape[0], shape[1]);
    if n == 0 {
        return Err(PyValueError::new_err(
            "transitions: a DFA needs at least one state",
        ));
    }
    let (acc, acc_shape) = convert::bool_array(accepting, "accepting")?;
    if acc_shape.len() != 1 || acc_shape[0] != n {
        return Err(PyValueError::new_err(format!(
            "accepting: expected a mask of n_states = {n} booleans, got shape {acc_shape:?}"
        )));
    }
    let start = convert::int(start, "start")?;
    Dfa::from_table(k, &t, acc, start, sink_accepting, require_sinks).py()
}

fn op_of(name: &str) -> PyResult<BoolOp> {
    Ok(match name {
        "and" => BoolOp::And,
        "or" => BoolOp::Or,
        "xor" => BoolOp::Xor,
        "minus" => BoolOp::Minus,
        _ => {
            return Err(PyValueError::new_err(format!(
                "op: expected 'and', 'or', 'xor' or 'minus', got {name:?}"
            )))
        }
    })
}

pub(crate) fn word_list(py: Python<'_>, w: Option<Vec<i64>>) -> PyResult<Py<PyAny>> {
    Ok(match w {
        None => py.None(),
        Some(w) => PyList::new(py, w)?.into_any().unbind(),
    })
}

#[pymethods]
impl PyDfa {
    #[new]
    #[pyo3(signature = (transitions, accepting, start = None, *, sink_accepting = false))]
    fn new(
        py: Python<'_>,
        transitions: &Bound<'_, PyAny>,
        accepting: &Bound<'_, PyAny>,
        start: Option<&Bound<'_, PyAny>>,
        sink_accepting: bool,
    ) -> PyResult<Self> {
        let zero = 0i64.into_pyobject(py)?.into_any();
        let start = start.unwrap_or(&zero);
        Ok(Self::raw(build(
            transitions,
            accepting,
            start,
            sink_accepting,
            true,
        )?))
    }

    /// The transition table, ``int64 [n_states, n_tokens]`` (read-only).
    #[getter]
    fn transitions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let t: Vec<i64> = self
            .dfa
            .transitions()
            .iter()
            .map(|&x| i64::from(x))
            .collect();
        let arr = t
            .into_pyarray(py)
            .reshape([self.dfa.n_states(), self.dfa.n_tokens()])?;
        readonly(arr.into_any())
    }

    /// The accepting mask, ``bool [n_states]`` (read-only).
    #[getter]
    fn accepting<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        readonly(self.dfa.accepting().to_vec().into_pyarray(py).into_any())
    }

    /// The initial state.
    #[getter]
    fn start(&self) -> usize {
        self.dfa.start()
    }

    /// The number of states (of this table, reachable or not).
    #[getter]
    fn n_states(&self) -> usize {
        self.dfa.n_states()
    }

    /// The size of the alphabet.
    #[getter]
    fn n_tokens(&self) -> usize {
        self.dfa.n_tokens()
    }

    /// Whether every accepting state is a sink.
    #[getter]
    fn accepting_are_sinks(&self) -> bool {
        self.dfa.accepting_are_sinks()
    }

    /// Whether this DFA is already in canonical minimal form.
    fn is_canonical(&self, py: Python<'_>) -> PyResult<bool> {
        Ok(self.is_canon || *self.canon_py(py)? == self.dfa)
    }

    /// The canonical minimal DFA: states renumbered by breadth-first search from the start,
    /// tokens in order. Bisimilar DFAs have identical canonical forms.
    fn minimize(&self, py: Python<'_>) -> PyResult<Self> {
        Ok(Self::canonical(self.canon_py(py)?.clone()))
    }

    /// A copy with every accepting state made a sink (it changes the language of a DFA whose
    /// accepting states were not sinks).
    fn sink_accepting(&self) -> Self {
        let mut d = self.dfa.clone();
        d.make_accepting_sinks();
        Self::raw(d)
    }

    /// The progression A/w by a token or a word, in canonical form.
    ///
    /// Progressing a canonical DFA only prunes and renumbers states; a DFA not yet canonical is
    /// minimised once.
    fn advance(&self, word: &Bound<'_, PyAny>) -> PyResult<Self> {
        let w = convert::word(word, "word")?;
        let c = self.canon_py(word.py())?;
        c.check_word(&w).py()?;
        let mut scratch = rad_core::dfa::minimize::Scratch::default();
        let mut out = Dfa::placeholder(c.n_tokens());
        c.renumber_into(c.run(&w), &mut scratch, &mut out);
        Ok(Self::canonical(out))
    }

    /// Whether the DFA accepts the word (a sequence of tokens).
    fn accepts(&self, word: &Bound<'_, PyAny>) -> PyResult<bool> {
        let w = convert::word(word, "word")?;
        self.dfa.accepts(&w).py()
    }

    /// The task reward: +1 if the DFA accepts everything (A⊤), −1 if it accepts nothing (A⊥;
    /// 0 when ``binary``), else 0.
    #[pyo3(signature = (binary = false))]
    fn reward(&self, py: Python<'_>, binary: bool) -> PyResult<i32> {
        let c = self.canon_py(py)?;
        Ok(rad_core::dfa::batch::row_reward(
            c.n_states() as i64,
            c.accepting()[0],
            binary,
        ))
    }

    /// Whether the DFA accepts every word (it is bisimilar to A⊤).
    fn is_accepting(&self, py: Python<'_>) -> PyResult<bool> {
        Ok(self.reward(py, false)? == 1)
    }

    /// Whether the DFA accepts no word (it is bisimilar to A⊥).
    fn is_rejecting(&self, py: Python<'_>) -> PyResult<bool> {
        Ok(self.reward(py, false)? == -1)
    }

    /// Whether the two DFAs accept the same language (Hopcroft–Karp, no product built).
    fn is_bisimilar(&self, other: PyRef<'_, PyDfa>) -> bool {
        ops::is_bisimilar(&self.dfa, &other.dfa)
    }

    /// A shortest word accepted by exactly one of the two DFAs, or ``None`` if they are
    /// bisimilar. Among shortest words, the least in token order.
    fn shortest_distinguishing_word(
        &self,
        py: Python<'_>,
        other: PyRef<'_, PyDfa>,
    ) -> PyResult<Py<PyAny>> {
        let w = ops::shortest_distinguishing_word(&self.dfa, &other.dfa).py()?;
        word_list(py, w)
    }

    /// A shortest accepted word (``[]`` if the start accepts), or ``None`` if the language is
    /// empty.
    fn shortest_accepting_word(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        word_list(py, ops::shortest_accepting_word(&self.dfa))
    }

    /// The reachable product with ``other`` under ``op`` (``'and'``, ``'or'``, ``'xor'``,
    /// ``'minus'``), in canonical form; ``ValueError`` past ``max_states`` product states.
    #[pyo3(signature = (other, op, max_states = DEFAULT_MAX_PRODUCT_STATES))]
    fn product(&self, other: &Bound<'_, PyAny>, op: &str, max_states: usize) -> PyResult<Self> {
        self.combine(other, op_of(op)?, max_states)
    }

    // The operators answer NotImplemented for a non-DFA, so that Python tries the other
    // operand (`DFA & CDFA` is `CDFA.__rand__`) and otherwise raises its usual TypeError.
    fn __and__(&self, other: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        self.operator(other, BoolOp::And)
    }

    fn __or__(&self, other: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        self.operator(other, BoolOp::Or)
    }

    fn __xor__(&self, other: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        self.operator(other, BoolOp::Xor)
    }

    fn __sub__(&self, other: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        self.operator(other, BoolOp::Minus)
    }

    /// The complement. Its accepting states are generally not sinks.
    fn __invert__(&self, py: Python<'_>) -> PyResult<Self> {
        let c = self.canon_py(py)?;
        let d = interruptible(py, c, ops::complement_with)?;
        Ok(Self::canonical(d))
    }

    fn __richcmp__(&self, other: &Bound<'_, PyAny>, op: CompareOp) -> PyResult<Py<PyAny>> {
        let py = other.py();
        let Ok(other) = other.cast::<PyDfa>() else {
            return Ok(py.NotImplemented());
        };
        let eq = self.canon_py(py)? == other.get().canon_py(py)?;
        Ok(match op {
            CompareOp::Eq => eq.into_pyobject(py).unwrap().to_owned().into_any().unbind(),
            CompareOp::Ne => (!eq)
                .into_pyobject(py)
                .unwrap()
                .to_owned()
                .into_any()
                .unbind(),
            _ => py.NotImplemented(),
        })
    }

    fn __hash__(&self, py: Python<'_>) -> PyResult<u64> {
        let mut h = DefaultHasher::new();
        self.canon_py(py)?.hash(&mut h);
        Ok(h.finish())
    }

    fn __repr__(&self) -> String {
        let acc: Vec<usize> = self
            .dfa
            .accepting()
            .iter()
            .enumerate()
            .filter(|(_, &a)| a)
            .map(|(i, _)| i)
            .collect();
        format!(
            "DFA(n_states={}, n_tokens={}, start={}, accepting={acc:?})",
            self.dfa.n_states(),
            self.dfa.n_tokens(),
            self.dfa.start()
        )
    }

    /// A JSON-friendly dict: ``{"transitions": [[...]], "accepting": [...], "start": int}``.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let k = self.dfa.n_tokens();
        let rows = PyList::empty(py);
        for row in self.dfa.transitions().chunks(k) {
            rows.append(PyList::new(py, row)?)?;
        }
        d.set_item("transitions", rows)?;
        d.set_item("accepting", PyList::new(py, self.dfa.accepting())?)?;
        d.set_item("start", self.dfa.start())?;
        Ok(d)
    }

    /// The inverse of ``to_dict``.
    #[staticmethod]
    #[pyo3(signature = (data, *, sink_accepting = false))]
    fn from_dict(data: &Bound<'_, PyAny>, sink_accepting: bool) -> PyResult<Self> {
        let get = |key: &str| {
            data.get_item(key)
                .map_err(|_| PyValueError::new_err(format!("data: missing key {key:?}")))
        };
        let start = get("start")?;
        // Dicts written by to_dict of a complement or xor have non-sink accepting states.
        let dfa = build(
            &get("transitions")?,
            &get("accepting")?,
            &start,
            sink_accepting,
            false,
        )?;
        Ok(Self::raw(dfa))
    }

    /// Graphviz source: states as circles (accepting doubled), one edge per target labelled
    /// with its tokens.
    fn to_dot(&self) -> String {
        let d = &self.dfa;
        let mut s = String::from("digraph DFA {\n  rankdir=LR;\n  __start [shape=point];\n");
        for q in 0..d.n_states() {
            let shape = if d.accepting()[q] {
                "doublecircle"
            } else {
                "circle"
            };
            s.push_str(&format!("  {q} [shape={shape}];\n"));
        }
        s.push_str(&format!("  __start -> {};\n", d.start()));
        for q in 0..d.n_states() {
            let mut by_target: Vec<(usize, Vec<usize>)> = Vec::new();
            for a in 0..d.n_tokens() {
                let t = d.next_state(q, a);
                match by_target.iter_mut().find(|(x, _)| *x == t) {
                    Some((_, v)) => v.push(a),
                    None => by_target.push((t, vec![a])),
                }
            }
            for (t, tokens) in by_target {
                let label: Vec<String> = tokens.iter().map(ToString::to_string).collect();
                s.push_str(&format!("  {q} -> {t} [label=\"{}\"];\n", label.join(",")));
            }
        }
        s.push_str("}\n");
        s
    }

    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let from_dict = py.get_type::<PyDfa>().getattr("from_dict")?;
        let args = PyTuple::new(py, [slf.get().to_dict(py)?])?;
        Ok((from_dict, args))
    }
}
