//! The one error type of `rad_core`: every fallible function returns [`Result<T>`].

/// Why an operation of `rad_core` refused its input.
///
/// Each variant names the argument at fault and the bound it broke, so that the Python binding
/// can turn it into a `ValueError` whose message a user can act on.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    /// An argument is out of its allowed range or has the wrong shape.
    #[error("{arg}: {msg}")]
    Invalid {
        /// The argument's name as the Python user sees it.
        arg: &'static str,
        /// What is wrong and what was expected.
        msg: String,
    },
    /// An accepting state has a transition that leaves it.
    #[error(
        "accepting: state {state} is accepting but token {token} leads to state {target}; \
         accepting states must be sinks (pass sink_accepting=True to make them so)"
    )]
    AcceptingNotSink {
        /// The offending accepting state.
        state: usize,
        /// A token whose transition leaves it.
        token: usize,
        /// Where that transition goes.
        target: usize,
    },
    /// Two DFAs over different alphabets were combined.
    #[error("other: n_tokens differ ({left} vs {right}); both DFAs need the same alphabet")]
    AlphabetMismatch {
        /// `n_tokens` of the left operand.
        left: usize,
        /// `n_tokens` of the right operand.
        right: usize,
    },
    /// An env was stepped before its first reset, or after its episode ended without a reset.
    #[error("{}", reset_needed_message(*.env, *.ended))]
    ResetNeeded {
        /// The env's index in its batch.
        env: usize,
        /// Its episode ended (true) or it was never reset (false).
        ended: bool,
    },
    /// A buffer sized by an argument could not be allocated.
    #[error("{arg}: cannot allocate {bytes} bytes")]
    OutOfMemory {
        /// The argument that sized the buffer.
        arg: &'static str,
        /// The bytes asked for.
        bytes: u128,
    },
    /// The caller asked a long computation to stop (in Python: Ctrl-C).
    #[error("interrupted")]
    Interrupted,
    /// A product grew past its state bound.
    #[error("max_states: the reachable product has more than {bound} states")]
    TooLarge {
        /// The bound that was exceeded.
        bound: usize,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(arg: &'static str, msg: impl Into<String>) -> Self {
        Error::Invalid {
            arg,
            msg: msg.into(),
        }
    }
}

fn reset_needed_message(env: usize, ended: bool) -> String {
    if ended {
        format!(
            "env {env}'s episode has ended; reset it (with a reset mask) before stepping it again"
        )
    } else {
        format!("env {env} has never been reset; call reset() first")
    }
}

/// Checks that the buffer or argument `arg` has `want` entries.
///
/// # Errors
/// [`Error::Invalid`] naming `arg` otherwise.
pub fn check_len(arg: &'static str, got: usize, want: usize) -> Result<()> {
    if got == want {
        Ok(())
    } else {
        Err(Error::invalid(
            arg,
            format!("expected {want} entries, got {got}"),
        ))
    }
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
