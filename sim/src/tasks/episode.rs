//! An episode as one supervisor tree on the robot's node (the actor-tree path).
//!
//! The episode supervisor is named `episode-<n>`; each action it takes is a law supervisor
//! (owning its controllers' actors) served as `cb/<node>/law/episode-<n>.<k>` for the episode's
//! `k`-th law, started when the action starts and stopped when it ends. A schema used as an
//! action takes its laws as actions of the same episode. At the episode's end (the next reset,
//! or the environment dropped) the supervisor tears down whatever of its tree is still running
//! and waits until it has stopped, so no law of one episode outlives it into the next.

use super::*;

/// The supervisor of one episode (see the module documentation).
#[derive(Debug)]
pub(super) struct EpisodeTree {
    number: u64,
    name: String,
    /// Laws started so far in this episode.
    started: u64,
    /// The action supervisors still running.
    running: Vec<Law>,
}

impl EpisodeTree {
    /// The supervisor of the episode numbered `n`.
    pub(super) fn new(n: u64) -> Self {
        Self {
            number: n,
            name: format!("episode-{n}"),
            started: 0,
            running: Vec::new(),
        }
    }

    pub(super) fn number(&self) -> u64 {
        self.number
    }

    #[cfg(test)]
    pub(super) fn name(&self) -> &str {
        &self.name
    }

    /// Starts the supervisor of the episode's next law action; returns its index among the
    /// running ones and its name.
    pub(super) async fn start_action(
        &mut self,
        node: Arc<Node>,
        law: ControlLaw,
        config: LawConfig,
    ) -> Result<(usize, String), cb_actors::BindError> {
        self.started += 1;
        let name = format!("{}.{}", self.name, self.started);
        let law = Law::start(node, &name, law, config).await?;
        self.running.push(law);
        Ok((self.running.len() - 1, name))
    }

    /// The running action supervisor at `index`.
    pub(super) fn action(&mut self, index: usize) -> &mut Law {
        &mut self.running[index]
    }

    /// Stops the action supervisor at `index` (its controllers torn down, its effectors
    /// holding).
    pub(super) async fn end_action(&mut self, index: usize) {
        if index < self.running.len() {
            self.running.remove(index).stop().await;
        }
    }

    /// Tears the whole tree down: every action supervisor still running is stopped, and
    /// waited for.
    pub(super) async fn end(self) {
        for law in self.running.into_iter().rev() {
            law.stop().await;
        }
    }

    /// Laws started in this episode.
    #[cfg(test)]
    pub(super) fn laws(&self) -> u64 {
        self.started
    }
}
