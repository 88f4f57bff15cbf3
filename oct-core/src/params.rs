//! The workspace's one parameter pattern (as linfa's): a `*Params` struct is plain data
//! with public fields that a caller fills in freely; [`Check`] says which values are
//! valid, and `params.check()` turns it into a [`Checked`] value, which exists only if
//! every value passed. Constructors (`PiFusion::new`, `ConsensusRotation::new`, ...) check
//! once and keep the `Checked` copy, so nothing is re-checked per frame and a value that
//! was never checked cannot sit in a running component.
//!
//! ```
//! use oct_core::params::Checked;
//! use oct_core::synth::NurdParams;
//! let p = NurdParams { max_shift: 6.0, ..NurdParams::default() };
//! let checked: Checked<NurdParams> = p.check()?;   // the first bad value is named
//! assert_eq!(checked.max_shift, 6.0);                // read access to every field
//! assert!(NurdParams { max_shift: f32::NAN, ..p }.check().is_err());
//! # Ok::<(), oct_core::Error>(())
//! ```

use std::ops::Deref;

/// Settings whose values can be checked: the rules of one `*Params` struct.
///
/// Each implementor also has an inherent `check(&self) -> Result<Checked<Self>, _>`
/// (so no trait import is needed to call it); [`Checked::new`] is the same for generic
/// code.
pub trait Check: Clone {
    /// The error a refusal is (the crate's error type).
    type Error;

    /// Checks every value, naming the first that is out of range.
    fn check_values(&self) -> Result<(), Self::Error>;
}

/// Parameters that passed their [`Check`]: made only by [`Checked::new`] (or the struct's
/// `check()`), read through `Deref`, never changed in place. To change a value, take the
/// parameters out ([`Checked::into_inner`]), change them and check again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checked<P>(P);

impl<P: Check> Checked<P> {
    /// Checks `params`.
    pub fn new(params: P) -> Result<Self, P::Error> {
        params.check_values()?;
        Ok(Self(params))
    }
}

impl<P> Checked<P> {
    /// The checked parameters.
    pub fn get(&self) -> &P {
        &self.0
    }

    /// The parameters, to change and check again.
    pub fn into_inner(self) -> P {
        self.0
    }
}

impl<P> Deref for Checked<P> {
    type Target = P;
    fn deref(&self) -> &P {
        &self.0
    }
}

impl<P> AsRef<P> for Checked<P> {
    fn as_ref(&self) -> &P {
        &self.0
    }
}

#[cfg(feature = "serde")]
impl<P: serde::Serialize> serde::Serialize for Checked<P> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, PartialEq)]
    struct Gain {
        k: f64,
    }

    impl Check for Gain {
        type Error = String;
        fn check_values(&self) -> Result<(), String> {
            if self.k > 0.0 { Ok(()) } else { Err(format!("k = {} must be > 0", self.k)) }
        }
    }

    #[test]
    fn only_valid_values_become_checked() {
        assert_eq!(Checked::new(Gain { k: -1.0 }), Err("k = -1 must be > 0".to_string()));
        let c = Checked::new(Gain { k: 2.0 }).unwrap();
        assert_eq!(c.k, 2.0);
        assert_eq!(c.get(), &Gain { k: 2.0 });
        let mut back = c.into_inner();
        back.k = 0.0;
        assert!(Checked::new(back).is_err());
    }
}
