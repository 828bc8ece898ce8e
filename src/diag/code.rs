//! The table of diagnostic codes: one [`Code`] per kind of problem any stage reports. The
//! string form (`rpgc::unknown_agent`, …) is stable: it is printed, written to `check
//! --format json` and named in docs/language.md's table, so a variant's string never changes.

use std::fmt;

use serde::{Serialize, Serializer};

macro_rules! codes {
    ($($(#[$doc:meta])* $variant:ident => $text:literal,)*) => {
        /// A stable diagnostic code. Compare codes as values, never as strings.
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Code {
            $($(#[$doc])* $variant,)*
        }

        impl Code {
            /// Every code, in the order of the table.
            pub const ALL: &'static [Code] = &[$(Code::$variant,)*];

            /// The stable string form, e.g. `rpgc::unknown_agent`.
            pub const fn as_str(self) -> &'static str {
                match self {
                    $(Code::$variant => $text,)*
                }
            }
        }
    };
}

codes! {
    /// The file could not be read as a spec (missing, a directory, too big, not UTF-8).
    Input => "rpgc::input",
    /// The text does not follow the grammar.
    Syntax => "rpgc::syntax",
    /// A seat index or seat pairing that the two-seat games cannot have.
    Seat => "rpgc::seat",
    /// An index expression that is not a whole number.
    Index => "rpgc::index",
    /// A loop range whose bounds are not whole numbers.
    Range => "rpgc::range",
    /// An outermost loop whose range runs backwards (`0..-1`).
    ReversedRange => "rpgc::reversed_range",
    /// Loops that expand to more agents or terms than the limit.
    ExpansionLimit => "rpgc::expansion_limit",
    /// A name used in an expression that no param or loop defines.
    UnknownParam => "rpgc::unknown_param",
    /// A param declared twice.
    DuplicateParam => "rpgc::duplicate_param",
    /// A loop variable that hides a param or an outer loop variable.
    ShadowedName => "rpgc::shadowed_name",
    /// A term names an agent that is not declared.
    UnknownAgent => "rpgc::unknown_agent",
    /// An agent declared twice.
    DuplicateAgent => "rpgc::duplicate_agent",
    /// A base's objective may be lowered by a partner that is not trying to win with it.
    Rationality => "rpgc::rationality",
    /// A manipulator that shapes something other than a base.
    ManipulatorTarget => "rpgc::manipulator_target",
    /// A base shaped by more than one manipulator.
    TwoManipulators => "rpgc::two_manipulators",
    /// A manipulator with no term of its own.
    ManipulatorUnused => "rpgc::manipulator_unused",
    /// A manipulator used as a base's partner.
    ManipulatorPartner => "rpgc::manipulator_partner",
    /// A fixed agent given an objective.
    FixedLearner => "rpgc::fixed_learner",
    /// An agent that no term trains (warning).
    Untrained => "rpgc::untrained",
    /// A term weight that is zero, negative where it must not be, or not finite.
    Weight => "rpgc::weight",
    /// A base that plays with partners but not with itself (warning).
    PartnerPlay => "rpgc::partner_play",
    /// A mixed partner whose agents are all one agent (`a ~> a`, `a | a ~> b`).
    MixedSelf => "rpgc::mixed_self",
    /// A mixed partner and the term's `before`/`after` disagree (one without the other).
    SwitchCount => "rpgc::switch_count",
    /// A base's term counts a return that another agent makes in the base's own seat.
    MixedRational => "rpgc::mixed_rational",
    /// The algorithm trains nothing: no agents, or no agent with an objective.
    NoLearner => "rpgc::no_learner",
    /// A bad argument of a call through the Python package (a shape, a range, a param
    /// name): a problem of the call, not of a spec's text.
    PythonArgument => "rpgc::python::argument",
}

impl fmt::Display for Code {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Serialize for Code {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strings_are_unique_and_prefixed() {
        let mut seen = std::collections::HashSet::new();
        for c in Code::ALL {
            assert!(c.as_str().starts_with("rpgc::"), "{c}");
            assert!(seen.insert(c.as_str()), "{c} twice");
        }
    }

    #[test]
    fn serializes_as_its_string() {
        assert_eq!(
            serde_json::to_string(&Code::UnknownAgent).ok().as_deref(),
            Some("\"rpgc::unknown_agent\"")
        );
    }
}
