//! [`Invalid`]: a configuration value outside its allowed range, the one error every
//! `XxxConfig::check()` returns, with the small checks they share (integer and float ranges).
//!
//! Keys are relative to the section a `check()` belongs to (`steps`, not `episode.steps`); the
//! caller that knows the section adds it with [`Invalid::within`], and
//! [`crate::config::Config::validate`] turns the result into a `ConfigError` naming the layer
//! that set the key.
//!
//! Rank 0: uses nothing of the crate.

/// A value that breaks its rule: `key = value must be rule`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{key} = {value} must be {rule}")]
pub struct Invalid {
    /// The dotted key (relative to the section until [`Invalid::within`] adds it).
    pub key: String,
    /// The offending value, as TOML-ish text.
    pub value: String,
    /// The rule, naming the allowed range, e.g. `in [1, 4096]`.
    pub rule: String,
}

/// The result of a check.
pub type Check = Result<(), Invalid>;

impl Invalid {
    /// `key = value` breaks `rule`.
    pub fn new(key: impl Into<String>, value: impl ToString, rule: impl Into<String>) -> Self {
        Self { key: key.into(), value: compact(value.to_string()), rule: rule.into() }
    }

    /// The same error with its key inside `section` (`steps` -> `episode.steps`).
    pub fn within(mut self, section: &str) -> Self {
        if !section.is_empty() {
            self.key = format!("{section}.{}", self.key);
        }
        self
    }
}

/// A float printed in full (`1e308` as 309 digits) in exponent form; any other text as it is.
fn compact(value: String) -> String {
    match value.parse::<f64>() {
        Ok(x) if value.len() > 17 && x.is_finite() => format!("{x:e}"),
        _ => value,
    }
}

/// Adds `section` to the key of a failed check.
pub fn within(section: &str, check: Check) -> Check {
    check.map_err(|e| e.within(section))
}

/// `Err` unless `ok`.
pub fn require(ok: bool, key: &str, value: impl ToString, rule: impl Into<String>) -> Check {
    if ok { Ok(()) } else { fail(key, value, rule) }
}

/// The error for `key = value`, which must satisfy `rule`.
pub fn fail(key: &str, value: impl ToString, rule: impl Into<String>) -> Check {
    Err(Invalid::new(key, value, rule))
}

/// An integer (of any integer type) in `[lo, hi]`.
pub fn int_in<T: Copy + ToString + TryInto<usize>>(key: &str, v: T, lo: usize, hi: usize) -> Check {
    let ok = v.try_into().is_ok_and(|x: usize| (lo..=hi).contains(&x));
    require(ok, key, v, format!("in [{lo}, {hi}]"))
}

/// A finite float > 0.
pub fn positive(key: &str, v: f64) -> Check {
    require(v.is_finite() && v > 0.0, key, v, "finite and > 0")
}

/// A finite float >= 0.
pub fn non_negative(key: &str, v: f64) -> Check {
    require(v.is_finite() && v >= 0.0, key, v, "finite and >= 0")
}

/// A float in `[lo, hi]`, or in `[lo, hi)` when `open_hi`.
pub fn float_in(key: &str, v: f64, lo: f64, hi: f64, open_hi: bool) -> Check {
    let ok = v >= lo && if open_hi { v < hi } else { v <= hi };
    require(ok, key, v, format!("in [{lo}, {hi}{}", if open_hi { ")" } else { "]" }))
}

/// Declares a config section: the struct with each field's doc comment, type, default and, where
/// the field has one of its own, its range side by side (`field: Type = default,` or `field: Type
/// = default => positive,` / `=> int_in(1, 64),` / `=> float_in(0.0, 1.0, false),`: a check of
/// this module called with the field's name and value, then the arguments). It builds the
/// section's `Default` from the defaults and `check_fields()` from the ranges, in field order;
/// the section's `check()` calls `check_fields()` and adds the rules that tie fields together.
/// A default is so written once in the code (configs/default.toml spells it out for readers, and
/// a test keeps the two equal; its `# Range:` lines are checked against `check()`).
macro_rules! config_section {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident {
            $(
                $(#[$fmeta:meta])*
                $fvis:vis $field:ident : $ty:ty = $default:expr $(=> $check:ident $(($($arg:expr),*))?)?
            ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        $vis struct $name {
            $( $(#[$fmeta])* $fvis $field : $ty, )*
        }

        impl Default for $name {
            fn default() -> Self {
                Self { $( $field: $default, )* }
            }
        }

        impl $name {
            /// The first field outside its own range (declared beside the field), keys inside
            /// the section.
            #[allow(dead_code)]
            pub(crate) fn check_fields(&self) -> $crate::check::Check {
                $( $( $crate::check::$check(stringify!($field), self.$field $(, $($arg),*)?)?; )? )*
                Ok(())
            }
        }
    };
}
pub(crate) use config_section;

/// Collapses a message into one line: its non-empty lines, trimmed, joined by "; " (an error
/// chain or a parser's report may hold several lines; the CLI prints one `rally: ...` line).
pub fn one_line(msg: &str) -> String {
    msg.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_check_names_its_key_inside_the_section() {
        let e = within("episode", int_in("steps", 0, 1, 10)).unwrap_err();
        assert_eq!(e, Invalid::new("episode.steps", 0, "in [1, 10]"));
        assert_eq!(e.to_string(), "episode.steps = 0 must be in [1, 10]");
    }

    #[test]
    fn a_huge_value_is_shown_in_exponent_form() {
        assert_eq!(Invalid::new("x", 1e308, "r").value, "1e308");
        assert_eq!(Invalid::new("x", -2.5e40, "r").value, "-2.5e40");
        assert_eq!(Invalid::new("x", 0.1, "r").value, "0.1");
        assert_eq!(Invalid::new("x", "\"builtin\"", "r").value, "\"builtin\"");
    }

    #[test]
    fn ranges_include_their_ends_unless_open() {
        assert!(float_in("x", 1.0, 0.0, 1.0, false).is_ok());
        assert!(float_in("x", 1.0, 0.0, 1.0, true).is_err());
        assert!(positive("x", f64::NAN).is_err());
        assert!(non_negative("x", 0.0).is_ok());
        assert!(positive("x", 0.0).is_err());
    }

    #[test]
    fn a_message_of_several_lines_becomes_one() {
        assert_eq!(one_line("TOML parse error\n  |\n\n  bad value \n"), "TOML parse error; |; bad value");
        assert_eq!(one_line("plain"), "plain");
        assert_eq!(one_line(""), "");
    }
}
