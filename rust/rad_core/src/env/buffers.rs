//! Caller-owned output buffers: the one vocabulary of every environment family.
//!
//! # Overview
//! An environment writes its outputs into flat, env-major slices: env `i` owns the `i`-th row
//! of every buffer, and a row of a buffer is one env's array of that output in C order. Each
//! family declares its buffers once, with [`buffers!`](crate::buffers), as two structs named
//! the same way everywhere:
//!
//! - `ObsMut<'a>` / `StepMut<'a>`: **borrowed** views (`&'a mut [T]` per field), what `reset`
//!   and `step` write into;
//! - `ObsBuffers` / `StepBuffers`: their **owned** twins (`Vec<T>` per field), for tests,
//!   benchmarks and Rust callers, with `new(n, &dims)` and `view()`.
//!
//! The declaration is also the single source of the outputs' names, dtypes and per-env shapes
//! ([`Rows::fields`]): the Python binding allocates numpy arrays from it and returns them under
//! these names. [`StepOut`] bundles what one step writes: the observation, the step outputs
//! and, for same-step autoreset, the final observations.

use crate::error::{Error, Result};

/// The element type of a buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    /// `u8`.
    U8,
    /// `bool` (one byte, 0 or 1).
    Bool,
    /// `i64`.
    I64,
    /// `f32`.
    F32,
}

/// One output buffer: its name, element type and the shape of one env's row.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    /// The output's name (also its key in Python).
    pub name: &'static str,
    /// Element type.
    pub dtype: Dtype,
    /// Shape of one env's row (empty for a scalar per env).
    pub shape: Vec<usize>,
}

impl Field {
    /// Entries per env.
    #[must_use]
    pub fn row_len(&self) -> usize {
        self.shape.iter().product()
    }
}

/// A borrowed buffer of any [`Dtype`], for building a view from untyped parts.
#[derive(Debug)]
pub enum SliceMut<'a> {
    /// `u8` entries.
    U8(&'a mut [u8]),
    /// `bool` entries.
    Bool(&'a mut [bool]),
    /// `i64` entries.
    I64(&'a mut [i64]),
    /// `f32` entries.
    F32(&'a mut [f32]),
}

impl SliceMut<'_> {
    /// The same buffer, borrowed again for a shorter lifetime (to build a view per call from
    /// buffers kept across calls).
    pub fn reborrow(&mut self) -> SliceMut<'_> {
        match self {
            SliceMut::U8(v) => SliceMut::U8(v),
            SliceMut::Bool(v) => SliceMut::Bool(v),
            SliceMut::I64(v) => SliceMut::I64(v),
            SliceMut::F32(v) => SliceMut::F32(v),
        }
    }
}

/// The element types a buffer may have.
pub trait Element: Copy + Default + Send + Sync + 'static {
    /// Its [`Dtype`].
    const DTYPE: Dtype;
    /// The typed slice inside `s`, or `None` for another dtype.
    fn typed(s: SliceMut<'_>) -> Option<&mut [Self]>;
}

macro_rules! element {
    ($t:ty, $variant:ident) => {
        impl Element for $t {
            const DTYPE: Dtype = Dtype::$variant;
            fn typed(s: SliceMut<'_>) -> Option<&mut [Self]> {
                match s {
                    SliceMut::$variant(v) => Some(v),
                    _ => None,
                }
            }
        }
    };
}
element!(u8, U8);
element!(bool, Bool);
element!(i64, I64);
element!(f32, F32);

/// Takes the next part of `parts` as the typed buffer of field `name`.
///
/// # Errors
/// [`Error::Invalid`] naming `name` if `parts` is exhausted or the part has another dtype.
pub fn take<'a, T: Element>(
    parts: &mut impl Iterator<Item = SliceMut<'a>>,
    name: &'static str,
) -> Result<&'a mut [T]> {
    let part = parts
        .next()
        .ok_or_else(|| Error::invalid(name, "missing buffer"))?;
    T::typed(part)
        .ok_or_else(|| Error::invalid(name, format!("expected a buffer of dtype {:?}", T::DTYPE)))
}

/// A set of borrowed env-major buffers (the `ObsMut` / `StepMut` of a family).
pub trait Rows<'a>: Sized + Send {
    /// The family's per-env sizes.
    type Dims;

    /// Name, dtype and per-env shape of every buffer, in declaration order.
    fn fields(d: &Self::Dims) -> Vec<Field>;

    /// Checks that every buffer holds exactly `n` rows.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the first buffer of the wrong length.
    fn check(&self, n: usize, d: &Self::Dims) -> Result<()>;

    /// Splits every buffer after `envs` rows.
    ///
    /// # Panics
    /// If a buffer has fewer than `envs` rows (callers [`check`](Rows::check) first).
    fn split_at(self, envs: usize, d: &Self::Dims) -> (Self, Self);

    /// The view over `parts`, one per field in [`fields`](Rows::fields) order.
    ///
    /// # Errors
    /// [`Error::Invalid`] if a part is missing or has another dtype.
    fn from_parts(parts: impl IntoIterator<Item = SliceMut<'a>>) -> Result<Self>;
}

/// Declares a family's borrowed buffers `$Mut<'a>` and their owned twin `$Owned` (see the
/// [module docs](crate::env::buffers)). Each field gives its element type and the shape of
/// one env's row as expressions over the dims binding:
///
/// ```text
/// buffers! {
///     /// Observation buffers.
///     ObsMut / ObsBuffers (d: Dims) {
///         /// `[N, C, G, G]` one-hot grid.
///         grid: u8 = [d.channels, d.grid_size, d.grid_size],
///         /// `[N]` task state counts.
///         n_states: i64 = [],
///     }
/// }
/// ```
///
/// A field may also repeat its row over an optional leading dim, `[dims] [per lead]` with
/// `lead: Option<usize>` (the shape gains `lead` in front when it is `Some`, or after the first
/// `at` dims with `[dims] [per lead, at at]`), and may exist only
/// under a condition, `[dims] if cond`: such fields come last, and a view built
/// [`from_parts`](Rows::from_parts) gives them an empty buffer once the parts run out. The task
/// layer ([`crate::env::task`]) uses both: one task row per env, or `C` conjunct rows and a
/// conjunct count.
#[macro_export]
macro_rules! buffers {
    (@len $d:ident [$($dim:expr),*] $([per $lead:expr $(, at $at:expr)?])? $(if $cond:expr)?) => {
        if true $(&& $cond)? {
            1 $(* $dim)* $(* Option::<usize>::from($lead).unwrap_or(1))?
        } else {
            0
        }
    };
    (@take $T:ty, $parts:ident, $field:ident) => {
        $crate::env::buffers::take::<$T>(&mut $parts, stringify!($field))?
    };
    (@take $T:ty, $parts:ident, $field:ident if $cond:expr) => {
        match $parts.next() {
            None => &mut [],
            Some(part) => <$T as $crate::env::buffers::Element>::typed(part).ok_or_else(|| {
                $crate::Error::invalid(
                    stringify!($field),
                    format!(
                        "expected a buffer of dtype {:?}",
                        <$T as $crate::env::buffers::Element>::DTYPE
                    ),
                )
            })?,
        }
    };
    (
        $(#[$meta:meta])*
        $Mut:ident / $Owned:ident ($d:ident: $Dims:ty) {
            $( $(#[$fmeta:meta])* $field:ident: $T:ty = [$($dim:expr),*]
               $([per $lead:expr $(, at $at:expr)?])? $(if $cond:expr)? ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug)]
        pub struct $Mut<'a> {
            $( $(#[$fmeta])* pub $field: &'a mut [$T], )*
        }

        $(#[$meta])*
        ///
        /// Owned: `new(n, &dims)` allocates zeroed rows for `n` envs, `view()` borrows them.
        #[derive(Clone, Debug, PartialEq)]
        pub struct $Owned {
            $( $(#[$fmeta])* pub $field: Vec<$T>, )*
        }

        impl $Owned {
            /// Zeroed buffers for `n` envs.
            #[must_use]
            #[allow(clippy::identity_op, unused_variables)]
            pub fn new(n: usize, $d: &$Dims) -> Self {
                Self { $( $field: vec![<$T>::default(); n * $crate::buffers!(@len $d [$($dim),*] $([per $lead $(, at $at)?])? $(if $cond)?)], )* }
            }

            /// The borrowed view.
            pub fn view(&mut self) -> $Mut<'_> {
                $Mut { $( $field: &mut self.$field, )* }
            }
        }

        impl $Mut<'_> {
            /// Copies row `j` of every buffer of `src` into this view.
            #[allow(clippy::identity_op, unused_variables, dead_code)]
            pub fn copy_row_from(&mut self, src: &$Mut<'_>, j: usize, $d: &$Dims) {
                $(
                    let len = $crate::buffers!(@len $d [$($dim),*] $([per $lead $(, at $at)?])? $(if $cond)?);
                    self.$field[j * len..(j + 1) * len]
                        .copy_from_slice(&src.$field[j * len..(j + 1) * len]);
                )*
            }
        }

        impl<'a> $crate::env::buffers::Rows<'a> for $Mut<'a> {
            type Dims = $Dims;

            #[allow(unused_variables)]
            fn fields($d: &$Dims) -> Vec<$crate::env::buffers::Field> {
                let mut fields = Vec::new();
                $( if true $(&& $cond)? {
                    let mut shape: Vec<usize> = Vec::new();
                    shape.extend_from_slice(&[$($dim),*]);
                    $( if let Some(l) = Option::<usize>::from($lead) {
                        shape.insert(0 $(+ $at)?, l);
                    } )?
                    fields.push($crate::env::buffers::Field {
                        name: stringify!($field),
                        dtype: <$T as $crate::env::buffers::Element>::DTYPE,
                        shape,
                    });
                } )*
                fields
            }

            #[allow(clippy::identity_op, unused_variables)]
            fn check(&self, n: usize, $d: &$Dims) -> $crate::Result<()> {
                $( $crate::error::check_len(
                    stringify!($field), self.$field.len(), n * $crate::buffers!(@len $d [$($dim),*] $([per $lead $(, at $at)?])? $(if $cond)?),
                )?; )*
                Ok(())
            }

            #[allow(clippy::identity_op, unused_variables)]
            fn split_at(self, envs: usize, $d: &$Dims) -> (Self, Self) {
                $( let $field = self.$field.split_at_mut(envs * $crate::buffers!(@len $d [$($dim),*] $([per $lead $(, at $at)?])? $(if $cond)?)); )*
                ($Mut { $( $field: $field.0, )* }, $Mut { $( $field: $field.1, )* })
            }

            fn from_parts(
                parts: impl IntoIterator<Item = $crate::env::buffers::SliceMut<'a>>,
            ) -> $crate::Result<Self> {
                let mut parts = parts.into_iter();
                Ok($Mut { $(
                    $field: $crate::buffers!(@take $T, parts, $field $(if $cond)?),
                )* })
            }
        }
    };
}

/// Everything one `step` writes.
#[derive(Debug)]
pub struct StepOut<O, S> {
    /// The observation after the step (the new episode's first where an env was reset).
    pub obs: O,
    /// The step's other outputs (rewards, flags, labels, episode statistics).
    pub step: S,
    /// Same-step autoreset only (required there): the observation before autoreset — the final
    /// observation of every env whose episode ended, and a copy of the observation in the other
    /// rows (so that it is every env's next observation, as torchrl wants it).
    pub final_obs: Option<O>,
}

impl<'a, O, S> StepOut<O, S>
where
    O: Rows<'a>,
    S: Rows<'a, Dims = O::Dims>,
{
    /// Checks every buffer for `n` envs; with `same_step`, that the final observations exist.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the first buffer of the wrong length, or `final_obs`.
    pub fn check(&self, n: usize, d: &O::Dims, same_step: bool) -> Result<()> {
        self.obs.check(n, d)?;
        self.step.check(n, d)?;
        match &self.final_obs {
            Some(f) => f
                .check(n, d)
                .map_err(|e| Error::invalid("final_obs", e.to_string())),
            None if same_step => Err(Error::invalid(
                "final_obs",
                "same-step autoreset needs buffers for the final observations",
            )),
            None => Ok(()),
        }
    }

    /// Splits every buffer after `envs` rows.
    pub fn split_at(self, envs: usize, d: &O::Dims) -> (Self, Self) {
        let (o0, o1) = self.obs.split_at(envs, d);
        let (s0, s1) = self.step.split_at(envs, d);
        let (f0, f1) = match self.final_obs {
            Some(f) => {
                let (a, b) = f.split_at(envs, d);
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        (
            StepOut {
                obs: o0,
                step: s0,
                final_obs: f0,
            },
            StepOut {
                obs: o1,
                step: s1,
                final_obs: f1,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Clone, Copy)]
    pub struct D {
        k: usize,
    }

    crate::buffers! {
        /// Test buffers.
        TestMut / TestBuffers (d: D) {
            /// `[N, 2, K]`.
            a: u8 = [2, d.k],
            /// `[N]`.
            b: f32 = [],
        }
    }

    #[test]
    fn fields_describe_the_declaration() {
        let f = TestMut::fields(&D { k: 3 });
        assert_eq!(f[0].name, "a");
        assert_eq!((f[0].dtype, f[0].shape.clone()), (Dtype::U8, vec![2, 3]));
        assert_eq!(
            (f[1].name, f[1].dtype, f[1].row_len()),
            ("b", Dtype::F32, 1)
        );
    }

    #[test]
    fn owned_views_split_by_rows_and_check_lengths() {
        let d = D { k: 3 };
        let mut owned = TestBuffers::new(4, &d);
        assert_eq!((owned.a.len(), owned.b.len()), (24, 4));
        let v = owned.view();
        v.check(4, &d).unwrap();
        assert!(v.check(5, &d).is_err());
        let (l, r) = v.split_at(1, &d);
        assert_eq!((l.a.len(), r.a.len(), l.b.len(), r.b.len()), (6, 18, 1, 3));
    }

    #[test]
    fn views_build_from_untyped_parts_in_order() {
        let (mut a, mut b) = (vec![0u8; 6], vec![0f32; 1]);
        let v = TestMut::from_parts([SliceMut::U8(&mut a), SliceMut::F32(&mut b)]).unwrap();
        v.b[0] = 1.5;
        assert_eq!(b, [1.5]);
        let (mut a, mut b) = (vec![0u8; 6], vec![0i64; 1]);
        let err = TestMut::from_parts([SliceMut::U8(&mut a), SliceMut::I64(&mut b)]).unwrap_err();
        assert!(err
            .to_string()
            .starts_with("b: expected a buffer of dtype F32"));
        assert!(TestMut::from_parts([SliceMut::U8(&mut a)]).is_err());
    }
}
