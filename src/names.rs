//! The names of the library's option values (`hull`, `3d`, `r40-steps`,
//! ...), declared once per type with [`value_names!`](crate::value_names).
//! The command line reads them through clap (the macro implements
//! `clap::ValueEnum`), the Python package and other library users through
//! [`Named::from_name`], so a value is spelled the same way everywhere and
//! an unknown one gets the same list of choices.

/// A type whose values have names.
pub trait Named: Sized + Copy + PartialEq + 'static {
    /// Every value with its name, in the order shown to users.
    const NAMES: &'static [(&'static str, Self)];

    /// The value's name.
    fn value_name(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(_, v)| *v == self)
            .map(|(n, _)| *n)
            .expect("every value is named")
    }

    /// The value named `name` (ASCII case ignored, as on the command
    /// line); `Err` names the option `what` and lists the choices.
    fn from_name(what: &str, name: &str) -> Result<Self, String> {
        Self::NAMES
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|(_, v)| *v)
            .ok_or_else(|| {
                let choices: Vec<&str> = Self::NAMES.iter().map(|(n, _)| *n).collect();
                format!(
                    "{what}: invalid value '{name}' (possible values: {})",
                    choices.join(", ")
                )
            })
    }
}

/// Names the values of a unit enum: implements [`Named`] and
/// `clap::ValueEnum` (each value with an optional help line for `--help`).
#[macro_export]
macro_rules! value_names {
    ($t:ty { $($name:literal => $value:expr $(, help = $help:literal)?;)+ }) => {
        impl $crate::names::Named for $t {
            const NAMES: &'static [(&'static str, Self)] = &[$(($name, $value)),+];
        }

        impl clap::ValueEnum for $t {
            fn value_variants<'a>() -> &'a [Self] {
                &[$($value),+]
            }

            fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
                $(
                    if *self == $value {
                        #[allow(unused_mut)]
                        let mut v = clap::builder::PossibleValue::new($name);
                        $(v = v.help($help);)?
                        return Some(v);
                    }
                )+
                None
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::Named;
    use crate::geometry::projection::ClipMode;
    use crate::targets::encode::CenterMode;

    #[test]
    fn names_read_back_ignoring_case_and_unknown_ones_list_the_choices() {
        assert_eq!(ClipMode::from_name("clip", "HULL"), Ok(ClipMode::Hull));
        assert_eq!(
            CenterMode::from_name("center", "3d"),
            Ok(CenterMode::Projected3d)
        );
        assert_eq!(CenterMode::Box2d.value_name(), "2d");
        assert_eq!(
            ClipMode::from_name("clip", "convex").unwrap_err(),
            "clip: invalid value 'convex' (possible values: hull, clamp, none)"
        );
    }

    #[test]
    fn clap_reads_the_same_names() {
        use clap::ValueEnum;
        for (name, value) in ClipMode::NAMES {
            assert_eq!(ClipMode::from_str(name, true).ok(), Some(*value));
            assert_eq!(value.to_possible_value().unwrap().get_name(), *name);
        }
        assert_eq!(ClipMode::value_variants().len(), ClipMode::NAMES.len());
    }
}
