//! The robot's link frames: each a chain from the root with its joints' places in the joint
//! state, its kinematics computed again only when those joints move, and continued from the
//! frame it shares the most of its chain with.

use cb_services::kinematics::{Chain, Kinematics};

use super::Sim;

/// A chain from the root to a link, with its joints' places in the joint state.
#[derive(Clone, Debug)]
pub(super) struct Frame {
    pub(super) chain: Chain,
    pub(super) joints: Vec<usize>,
    pub(super) kin: Kinematics,
    /// The joints' values `kin` was computed at, bit for bit (`None`: never computed): a frame
    /// whose joints did not move is not computed again.
    at: Option<Vec<u64>>,
    /// A frame whose chain begins as this one's does (a hand's, for a fingertip), and how
    /// many segments they share: this one's kinematics continue from it
    /// ([`Chain::compute_from`]), the same bit for bit.
    parent: Option<(usize, usize)>,
}

impl Frame {
    pub(super) fn new(chain: Chain, joints: Vec<usize>) -> Self {
        let kin = chain.workspace();
        Self {
            chain,
            joints,
            kin,
            at: None,
            parent: None,
        }
    }
}

impl Sim {
    /// Every frame's kinematics at the joints' values.
    pub(super) fn compute_frames(&mut self) {
        let mut q = Vec::new();
        for f in 0..self.frames.len() {
            self.compute_frame(f, &mut q);
        }
    }

    /// Frames `frames`' kinematics at the joints' values.
    pub(super) fn compute_some(&mut self, frames: &[usize]) {
        let mut q = Vec::new();
        for &f in frames {
            self.compute_frame(f, &mut q);
        }
    }

    /// Gives each frame the one whose chain it shares most of, if any: one with fewer
    /// segments, or as many and made before it, so no frame continues from itself in the end.
    pub(super) fn share_prefixes(&mut self) {
        let n = self.frames.len();
        for f in 0..n {
            let (len, mut best) = (self.frames[f].chain.dof(), None);
            for p in (0..n).filter(|&p| p != f) {
                let plen = self.frames[p].chain.dof();
                if plen > len || (plen == len && p > f) {
                    continue;
                }
                let shared = self.frames[f].chain.shared_prefix(&self.frames[p].chain);
                // A direct chain's segment `i` is its joint `i`.
                let same_joints =
                    self.frames[f].joints[..shared] == self.frames[p].joints[..shared];
                if shared > 0 && same_joints && best.is_none_or(|(_, s)| shared > s) {
                    best = Some((p, shared));
                }
            }
            self.frames[f].parent = best;
        }
        for f in 0..n {
            if let Some((p, _)) = self.frames[f].parent
                && !self.frames[p].kin.keeps_partials()
            {
                self.frames[p].kin = self.frames[p].chain.workspace().keeping_partials();
            }
        }
    }

    /// Frame `f`'s kinematics at the joints' values (`q`: a buffer for them), unless they are
    /// the values it was last computed at; its parent's first, if it continues from one.
    pub(super) fn compute_frame(&mut self, f: usize, q: &mut Vec<f64>) {
        let parent = self.frames[f].parent;
        if let Some((p, _)) = parent {
            self.compute_frame(p, q);
        }
        let frame = &self.frames[f];
        q.clear();
        q.extend(frame.joints.iter().map(|&j| self.joints[j].q));
        if let Some(at) = &frame.at
            && at.iter().copied().eq(q.iter().map(|v| v.to_bits()))
        {
            return;
        }
        let (frame, from) = match parent {
            Some((p, shared)) if p < f => {
                let (before, rest) = self.frames.split_at_mut(f);
                (&mut rest[0], Some((&before[p], shared)))
            }
            Some((p, shared)) => {
                let (before, rest) = self.frames.split_at_mut(p);
                (&mut before[f], Some((&rest[0], shared)))
            }
            None => (&mut self.frames[f], None),
        };
        match from {
            Some((parent, shared)) => {
                frame
                    .chain
                    .compute_from(q, &mut frame.kin, &parent.kin, shared)
            }
            None => frame.chain.compute(q, &mut frame.kin),
        }
        .expect("joint values are finite and of the chain's length");
        let at = frame.at.get_or_insert_with(Vec::new);
        at.clear();
        at.extend(q.iter().map(|v| v.to_bits()));
    }
}
