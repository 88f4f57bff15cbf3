//! Shapes, indices and lists in words, for messages: `832 x 512` rather than `[832, 512]`,
//! `sheath, tissue and lumen` rather than `["sheath", "tissue", "lumen"]`.
//!
//! Every error message of the workspace is written for a person reading a log; these
//! wrappers keep Rust's `Debug` spelling out of them.
//!
//! ```
//! use oct_core::text::{At, List, OneOf, Shape};
//! assert_eq!(Shape(&[832, 512]).to_string(), "832 x 512");
//! assert_eq!(format!("NaN{}", At(&[3, 40])), "NaN at index (3, 40)");
//! assert_eq!(format!("NaN{}", At(&[])), "NaN");
//! assert_eq!(List(&["sheath", "tissue", "lumen"]).to_string(), "sheath, tissue and lumen");
//! assert_eq!(OneOf(&["noise", "speckle"]).to_string(), "noise or speckle");
//! ```

use std::fmt;

/// An array shape: its axis lengths joined by ` x ` (`a scalar` for no axes).
#[derive(Debug, Clone, Copy)]
pub struct Shape<'a>(pub &'a [usize]);

impl fmt::Display for Shape<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() {
            return f.write_str("a scalar");
        }
        for (k, n) in self.0.iter().enumerate() {
            if k > 0 {
                f.write_str(" x ")?;
            }
            write!(f, "{n}")?;
        }
        Ok(())
    }
}

/// Where in an array: ` at index (i, j, ...)`, with its leading space; nothing for a
/// scalar (no index), so `"{value}{}"` reads well either way.
#[derive(Debug, Clone, Copy)]
pub struct At<'a>(pub &'a [usize]);

impl fmt::Display for At<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() {
            return Ok(());
        }
        f.write_str(" at index (")?;
        for (k, i) in self.0.iter().enumerate() {
            if k > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{i}")?;
        }
        f.write_str(")")
    }
}

/// Items in words: `a`, `a and b`, `a, b and c`; `none` for no items.
#[derive(Debug, Clone, Copy)]
pub struct List<'a, T>(pub &'a [T]);

impl<T: fmt::Display> fmt::Display for List<'_, T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        join(f, self.0, " and ", "none")
    }
}

/// Alternatives in words: `a`, `a or b`, `a, b or c`; `nothing` for none.
#[derive(Debug, Clone, Copy)]
pub struct OneOf<'a, T>(pub &'a [T]);

impl<T: fmt::Display> fmt::Display for OneOf<'_, T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        join(f, self.0, " or ", "nothing")
    }
}

fn join<T: fmt::Display>(f: &mut fmt::Formatter<'_>, items: &[T], last: &str, empty: &str) -> fmt::Result {
    let n = items.len();
    if n == 0 {
        return f.write_str(empty);
    }
    for (k, item) in items.iter().enumerate() {
        match k {
            0 => {}
            _ if k + 1 == n => f.write_str(last)?,
            _ => f.write_str(", ")?,
        }
        write!(f, "{item}")?;
    }
    Ok(())
}

/// The fields in which the serialised `held` differs from `asked`, in words:
/// `alines 128 (asked for 256), branch "a" (asked for "b")`; `the configurations differ`
/// when they are not JSON objects or differ elsewhere (feature `serde`). For refusing a
/// checkpoint or model folder that holds another network than the one asked for.
///
/// ```
/// #[derive(serde::Serialize)]
/// struct Net { alines: usize, depth: usize }
/// let d = oct_core::text::field_differences(&Net { alines: 128, depth: 64 }, &Net { alines: 256, depth: 64 });
/// assert_eq!(d, "alines 128 (asked for 256)");
/// ```
#[cfg(feature = "serde")]
pub fn field_differences<T: serde::Serialize>(held: &T, asked: &T) -> String {
    use serde_json::Value;
    let (Ok(Value::Object(h)), Ok(Value::Object(a))) = (serde_json::to_value(held), serde_json::to_value(asked)) else {
        return "the configurations differ".into();
    };
    let mut fields: Vec<String> = h
        .iter()
        .filter_map(|(k, v)| {
            let w = a.get(k).unwrap_or(&Value::Null);
            (v != w).then(|| format!("{k} {v} (asked for {w})"))
        })
        .collect();
    fields.extend(a.iter().filter(|(k, _)| !h.contains_key(*k)).map(|(k, w)| format!("no {k} (asked for {w})")));
    if fields.is_empty() { "the configurations differ".into() } else { fields.join(", ") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_indices_and_lists_read_as_words() {
        assert_eq!(Shape(&[]).to_string(), "a scalar");
        assert_eq!(Shape(&[7]).to_string(), "7");
        assert_eq!(Shape(&[2, 832, 512]).to_string(), "2 x 832 x 512");
        assert_eq!(At(&[5]).to_string(), " at index (5)");
        assert_eq!(List::<&str>(&[]).to_string(), "none");
        assert_eq!(List(&["a"]).to_string(), "a");
        assert_eq!(List(&["a", "b"]).to_string(), "a and b");
        assert_eq!(List(&[1, 2, 3, 4]).to_string(), "1, 2, 3 and 4");
        assert_eq!(OneOf(&["a", "b", "c"]).to_string(), "a, b or c");
        assert_eq!(OneOf::<u8>(&[]).to_string(), "nothing");
    }
}
