//! Resource maps for transfer: `FROM=TO` pairs as a user writes them (`cb schema transfer
//! --map`), turned into the renaming a schema's transfer applies.
//!
//! Node renames (`a/*=b/*`) apply first, in order, each to the results of the ones before.
//! Then every resource pair applies at once to the names those renames left (so `a/*=b/*` then
//! `b/x=b/y` sends `a/x` to `b/y`), or, failing that, to the original name: a swap
//! `l=r`, `r=l` swaps, whatever other pairs come with it, and `a=b`, `b=c` sends `a` to `b`
//! (one substitution, not a chain).

use std::collections::BTreeMap;

use cb_services::ResourceName;

use crate::contract::{self, Address};

/// Why a map was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum MapError {
    #[error("--map `{0}`: write FROM=TO")]
    Form(String),
    #[error("--map `{pair}`: {reason}")]
    Name { pair: String, reason: String },
    #[error("`{0}` is mapped twice")]
    Twice(String),
}

/// The renaming `pairs` make of `bindings` (see the module documentation): every binding that
/// a pair renames, and every resource pair as written.
pub fn resource_map(
    pairs: &[impl AsRef<str>],
    bindings: &[ResourceName],
) -> Result<BTreeMap<ResourceName, ResourceName>, MapError> {
    let mut renamed: BTreeMap<ResourceName, ResourceName> = BTreeMap::new();
    let mut explicit: BTreeMap<ResourceName, ResourceName> = BTreeMap::new();
    for pair in pairs {
        let pair = pair.as_ref();
        let (from, to) = pair
            .split_once('=')
            .ok_or_else(|| MapError::Form(pair.to_string()))?;
        let bad = |reason: String| MapError::Name {
            pair: pair.to_string(),
            reason,
        };
        if let (Some(f), Some(t)) = (from.strip_suffix("/*"), to.strip_suffix("/*")) {
            for b in bindings {
                let now = renamed.get(b).unwrap_or(b);
                if let Ok(local) = contract::localize(now, f) {
                    let moved = Address::new(t, local.as_str()).map_err(|e| bad(e.to_string()))?;
                    renamed.insert(b.clone(), moved.name().clone());
                }
            }
            continue;
        }
        let from = ResourceName::new(from).map_err(|e| bad(e.to_string()))?;
        let to = ResourceName::new(to).map_err(|e| bad(e.to_string()))?;
        if explicit.insert(from.clone(), to).is_some() {
            return Err(MapError::Twice(from.to_string()));
        }
    }
    let mut out = BTreeMap::new();
    for b in bindings {
        let now = renamed.get(b).unwrap_or(b);
        match explicit.get(now).or_else(|| explicit.get(b)) {
            Some(to) => {
                out.insert(b.clone(), to.clone());
            }
            None if now != b => {
                out.insert(b.clone(), now.clone());
            }
            None => {}
        }
    }
    for (from, to) in explicit {
        out.entry(from).or_insert(to);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn n(s: &str) -> ResourceName {
        ResourceName::new(s).unwrap()
    }

    fn map(pairs: &[&str], bindings: &[&str]) -> BTreeMap<String, String> {
        let bindings: Vec<ResourceName> = bindings.iter().map(|b| n(b)).collect();
        resource_map(pairs, &bindings)
            .unwrap()
            .into_iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect()
    }

    fn pairs(p: &[(&str, &str)]) -> BTreeMap<String, String> {
        p.iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect()
    }

    /// Issue 14's defect: a left/right swap with a third pair came out as the identity (pairs
    /// were chased through each other as many times as there were pairs).
    #[test]
    fn a_swap_swaps_whatever_comes_with_it() {
        let bindings = ["d/left_arm", "d/right_arm", "d/head"];
        assert_eq!(
            map(
                &["d/left_arm=d/right_arm", "d/right_arm=d/left_arm"],
                &bindings
            ),
            pairs(&[("d/left_arm", "d/right_arm"), ("d/right_arm", "d/left_arm")])
        );
        assert_eq!(
            map(
                &[
                    "d/left_arm=d/right_arm",
                    "d/right_arm=d/left_arm",
                    "d/head=d/neck"
                ],
                &bindings
            ),
            pairs(&[
                ("d/head", "d/neck"),
                ("d/left_arm", "d/right_arm"),
                ("d/right_arm", "d/left_arm")
            ])
        );
    }

    #[test]
    fn node_renames_come_first_and_pairs_apply_to_their_results() {
        let bindings = ["dexter/left_camera.red", "dexter/head", "dexter/stereo.red"];
        assert_eq!(
            map(
                &[
                    "dexter/*=ubot5/*",
                    "ubot5/left_camera.red=ubot5/camera.red",
                    "ubot5/stereo.red=ubot5/depth.red"
                ],
                &bindings
            ),
            pairs(&[
                ("dexter/head", "ubot5/head"),
                ("dexter/left_camera.red", "ubot5/camera.red"),
                ("dexter/stereo.red", "ubot5/depth.red"),
                ("ubot5/left_camera.red", "ubot5/camera.red"),
                ("ubot5/stereo.red", "ubot5/depth.red"),
            ])
        );
        // Node renames chain, in order.
        assert_eq!(
            map(&["a/*=b/*", "b/*=c/*"], &["a/x"]),
            pairs(&[("a/x", "c/x")])
        );
    }

    #[test]
    fn one_substitution_not_a_chain() {
        assert_eq!(
            map(&["r/a=r/b", "r/b=r/c"], &["r/a", "r/b"]),
            pairs(&[("r/a", "r/b"), ("r/b", "r/c")])
        );
    }

    #[test]
    fn bad_maps_are_refused() {
        let b = [n("r/a")];
        assert_eq!(
            resource_map(&["nonsense"], &b),
            Err(MapError::Form("nonsense".into()))
        );
        assert_eq!(
            resource_map(&["r/a=r/b", "r/a=r/c"], &b),
            Err(MapError::Twice("r/a".into()))
        );
        assert!(matches!(
            resource_map(&["r/a=bad name"], &b),
            Err(MapError::Name { .. })
        ));
    }
}
