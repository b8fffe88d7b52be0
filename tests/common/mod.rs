//! What the live integration tests share.

use std::time::Duration;

use cb_actors::Law;
use cb_actors::contract::LawStatus;

const LIMIT: Duration = Duration::from_secs(30);

/// The law's next status whose state is `state` (a predicate tuple such as `0` or `-`); panics
/// with the last status seen if none comes within 30 s.
pub async fn wait_for(law: &mut Law, state: &str) -> LawStatus {
    let deadline = tokio::time::Instant::now() + LIMIT;
    let mut last = None;
    loop {
        let Ok(next) = tokio::time::timeout_at(deadline, law.next_status()).await else {
            panic!("the law never read {state}; its last status: {last:?}");
        };
        let s = next.expect("the law runs");
        if s.state == state.parse().expect("a state") {
            return s;
        }
        last = Some(format!("{s}"));
    }
}
