//! The textual syntax of control laws, for people at a terminal (`cb run`).
//!
//! ```text
//! law        = controller { "<|" controller }
//! controller = potential "(" resource [ "," resource ] "," resource ")"
//! potential  = "hooke" | "manipulability" | "joint_centring" | "harmonic"
//! ```
//!
//! A controller is `potential(feedback, effector)`, or `potential(feedback, reference, effector)`
//! for a potential that needs a reference (Hooke's law) or may take one (the harmonic
//! potential's goal). `a <| b` is the paper's `a ◁ b`, "a
//! subject-to b": `b` is superior, and `a` acts in its nullspace. The operator chains, most
//! inferior first, so `c <| b <| a` is the law whose controllers are `[a, b, c]` in decreasing
//! priority. `◁` may be written for `<|`. Whitespace is free.
//!
//! The text carries a law's controllers and their order; settings (gains, step bound,
//! projection) are the JSON form's. [`parse`] and [`print`] round-trip: `parse(print(law))` is
//! `law` for every law with default settings.

use cb_services::{ControlLaw, ControllerSpec, PotentialKind, ResourceName};

/// Why a text is not a law.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SyntaxError {
    #[error(
        "the law is empty: write e.g. `hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)`"
    )]
    Empty,
    #[error(
        "`{found}` is not a potential; the potentials are {}",
        potential_names()
    )]
    Potential { found: String },
    #[error("in `{controller}`: {reason}")]
    Controller { controller: String, reason: String },
}

fn potential_names() -> String {
    PotentialKind::ALL
        .iter()
        .map(|p| p.name())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Parses a law in the textual syntax (default settings).
pub fn parse(text: &str) -> Result<ControlLaw, SyntaxError> {
    let text = text.replace('◁', "<|");
    if text.trim().is_empty() {
        return Err(SyntaxError::Empty);
    }
    // Most inferior first in the text; most superior first in the law.
    let mut controllers = text
        .split("<|")
        .map(|c| controller(c.trim()))
        .collect::<Result<Vec<_>, _>>()?;
    controllers.reverse();
    Ok(ControlLaw::prioritized(controllers))
}

fn controller(text: &str) -> Result<ControllerSpec, SyntaxError> {
    let bad = |reason: String| SyntaxError::Controller {
        controller: text.to_string(),
        reason,
    };
    if text.is_empty() {
        return Err(bad("a controller is missing around `<|`".into()));
    }
    let (name, rest) = text
        .split_once('(')
        .ok_or_else(|| bad("write `potential(feedback, [reference,] effector)`".into()))?;
    let name = name.trim();
    let potential = PotentialKind::ALL
        .into_iter()
        .find(|p| p.name() == name)
        .ok_or_else(|| SyntaxError::Potential {
            found: name.to_string(),
        })?;
    let args = rest
        .trim_end()
        .strip_suffix(')')
        .ok_or_else(|| bad("the argument list is not closed with `)`".into()))?;
    let names = args
        .split(',')
        .map(|a| ResourceName::new(a.trim()).map_err(|e| bad(e.to_string())))
        .collect::<Result<Vec<_>, _>>()?;
    // Hooke's law takes a reference, the harmonic potential may (its goal), the others none.
    let (least, most) = match (potential.needs_reference(), potential.takes_reference()) {
        (true, _) => (3, 3),
        (false, true) => (2, 3),
        (false, false) => (2, 2),
    };
    if !(least..=most).contains(&names.len()) {
        let shape = match (least, most) {
            (3, _) => "3 resources (feedback, reference, effector)",
            (_, 3) => "2 or 3 resources (feedback, [goal,] effector)",
            _ => "2 resources (feedback, effector)",
        };
        return Err(bad(format!(
            "{} takes {shape}, got {}",
            potential.name(),
            names.len()
        )));
    }
    let with_reference = names.len() == 3;
    let mut names = names.into_iter();
    let feedback = names.next().expect("counted above");
    let reference = if with_reference { names.next() } else { None };
    let effector = names.next().expect("counted above");
    Ok(ControllerSpec {
        potential,
        feedback,
        reference,
        effector,
    })
}

/// Prints a law's controllers in the textual syntax, most inferior first.
pub fn print(law: &ControlLaw) -> String {
    law.controllers
        .iter()
        .rev()
        .map(|e| print_controller(&e.controller))
        .collect::<Vec<_>>()
        .join(" <| ")
}

pub fn print_controller(c: &ControllerSpec) -> String {
    match &c.reference {
        Some(r) => format!(
            "{}({}, {r}, {})",
            c.potential.name(),
            c.feedback,
            c.effector
        ),
        None => format!("{}({}, {})", c.potential.name(), c.feedback, c.effector),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const REACH: &str = "joint_centring(dexter/right_arm.joints, dexter/right_arm) <| \
                         hooke(dexter/right_hand.position, dexter/stereo.red, dexter/right_arm)";

    #[test]
    fn subject_to_puts_the_right_hand_side_first() {
        let law = parse(REACH).unwrap();
        assert_eq!(law.controllers.len(), 2);
        assert_eq!(
            law.controllers[0].controller.potential,
            PotentialKind::Hooke
        );
        assert_eq!(
            law.controllers[0]
                .controller
                .reference
                .as_ref()
                .unwrap()
                .as_str(),
            "dexter/stereo.red"
        );
        assert_eq!(
            law.controllers[1].controller.potential,
            PotentialKind::JointCentring
        );
        assert_eq!(
            print(&law),
            REACH.split_whitespace().collect::<Vec<_>>().join(" ")
        );
        assert_eq!(parse(&REACH.replace("<|", "◁")).unwrap(), law);
    }

    #[test]
    fn bad_texts_say_what_is_wrong() {
        let cases = [
            ("", "empty"),
            ("   ", "empty"),
            ("spring(a/b, a/c)", "the potentials are hooke"),
            ("hooke(a/b, a/c)", "takes 3 resources"),
            ("joint_centring(a/b, a/c, a/d)", "takes 2 resources"),
            ("harmonic(a/b)", "takes 2 or 3 resources"),
            ("harmonic(a/b, a/c, a/d, a/e)", "takes 2 or 3 resources"),
            ("hooke(a/b, a/c, a/d", "not closed"),
            ("hooke a/b", "write `potential("),
            ("hooke(a/b, a c, a/d)", "invalid resource name"),
            ("hooke(a/b, a/c, a/d) <|", "missing around"),
            ("<| hooke(a/b, a/c, a/d)", "missing around"),
        ];
        for (text, expected) in cases {
            let err = parse(text).unwrap_err().to_string();
            assert!(err.contains(expected), "{text:?}: {err}");
        }
    }

    fn name() -> impl Strategy<Value = ResourceName> {
        "[a-z][a-z0-9_.-]{0,8}/[a-z][a-z0-9_.-]{0,8}".prop_map(|s| ResourceName::new(s).unwrap())
    }

    fn spec() -> impl Strategy<Value = ControllerSpec> {
        (
            0..PotentialKind::ALL.len(),
            name(),
            name(),
            name(),
            any::<bool>(),
        )
            .prop_map(|(p, f, r, e, goal)| {
                let potential = PotentialKind::ALL[p];
                let with = potential.needs_reference() || (goal && potential.takes_reference());
                ControllerSpec {
                    potential,
                    feedback: f,
                    reference: with.then_some(r),
                    effector: e,
                }
            })
    }

    proptest! {
        #![proptest_config(crate::test_config(256))]
        #[test]
        fn text_round_trips_through_json(specs in proptest::collection::vec(spec(), 1..5)) {
            let law = ControlLaw::prioritized(specs);
            let text = print(&law);
            let parsed = parse(&text).unwrap();
            prop_assert_eq!(&parsed, &law);
            let json = serde_json::to_string(&parsed).unwrap();
            let back: ControlLaw = serde_json::from_str(&json).unwrap();
            prop_assert_eq!(print(&back), text);
        }
    }
}
