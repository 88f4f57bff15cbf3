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

use std::fmt::Display;
use std::ops::Deref;
use std::str::FromStr;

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

/// A parser of numbers in the closed range `lo ..= hi`, for a number typed as text: a
/// command-line option (clap's `value_parser`), a `NAME=VALUE` setting.
///
/// NaN, infinities and values outside the range are refused, as is text that is not a
/// number of type `T`; the message states the range, and clap prints it after the
/// option's name (`invalid value 'nan' for '--rate <HZ>': nan is outside 0.5 to 1000`).
/// The workspace's programs state the same range in each option's help as
/// `[range: LO to HI]`, and a test checks that help and parser agree.
///
/// ```
/// let hz = oct_core::params::in_range(0.5_f64, 1000.0);
/// assert_eq!(hz("32"), Ok(32.0));
/// assert!(hz("0").unwrap_err().contains("0.5 to 1000"));
/// assert!(hz("nan").is_err() && hz("inf").is_err() && hz("1e308").is_err());
/// let frames = oct_core::params::in_range(1_usize, 100_000);
/// assert!(frames("-1").unwrap_err().contains("1 to 100000"));
/// ```
pub fn in_range<T>(lo: T, hi: T) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync + 'static
where
    T: FromStr + PartialOrd + Display + Copy + Send + Sync + 'static,
{
    move |text: &str| {
        let v: T = text.trim().parse().map_err(|_| format!("`{text}` is not a number from {lo} to {hi}"))?;
        // NaN fails both comparisons.
        if v >= lo && v <= hi { Ok(v) } else { Err(format!("{} is outside {lo} to {hi}", text.trim())) }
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
    fn ranges_refuse_nan_infinities_and_the_outside() {
        let f = in_range(-1.0_f64, 2.5);
        for ok in ["-1", "2.5", "0", " 1e-3 "] {
            assert!(f(ok).is_ok(), "{ok}");
        }
        for bad in ["nan", "NaN", "inf", "-inf", "1e308", "-1.0000001", "2.6", "", "x", "1,5"] {
            assert!(f(bad).is_err(), "{bad}");
        }
        assert_eq!(f("3"), Err("3 is outside -1 to 2.5".to_string()));
        let n = in_range(1_u32, 10);
        assert_eq!(n("10"), Ok(10));
        for bad in ["0", "11", "-1", "1.5", "1e3", "nan"] {
            assert!(n(bad).is_err(), "{bad}");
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
