//! Long-term memory over Zenoh: a [`SchemaStore`] served so that other processes (and other
//! languages) list, load, save and remove schemas.
//!
//! `cb/<node>/memory/schemas`, contract `cb.schema_store`:
//! - `get` → [`StoreState`]: every schema file in the store, read from disk at each request, each
//!   as the whole schema or the reason it does not read;
//! - `update` or `replace` with [`StoreRequest`]: `{"save": <schema>}` (checked, then written
//!   atomically) or `{"remove": "<name>"}`. A request that does not parse, a schema that does not
//!   check, or a missing name is refused with the reason, and the store is left as it was.

use std::collections::BTreeMap;
use std::sync::Arc;

use cb_runtime::node::{Node, NodeError, Service, ServiceError, ServiceHandle};
use cb_runtime::wire::Contract;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::contract::{self, ServiceKind};
use crate::memory::{MemoryError, Schema, SchemaStore};

/// A request to the store.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum StoreRequest {
    Save(Box<Schema>),
    Remove(String),
}

/// One stored file: the schema, or why it does not read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stored {
    Schema(Box<Schema>),
    Unreadable(String),
}

/// The store's state: its directory and every schema in it by name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoreState {
    pub dir: String,
    pub schemas: BTreeMap<String, Stored>,
}

struct StoreService {
    store: SchemaStore,
}

impl StoreService {
    fn state(&self) -> Result<StoreState, MemoryError> {
        let listed = self.store.list()?;
        Ok(StoreState {
            dir: self.store.dir().display().to_string(),
            schemas: listed
                .into_iter()
                .map(|l| {
                    let s = match l.schema {
                        Ok(s) => Stored::Schema(Box::new(s)),
                        Err(e) => Stored::Unreadable(e.to_string()),
                    };
                    (l.name, s)
                })
                .collect(),
        })
    }
}

impl Service for StoreService {
    fn contract(&self) -> Contract {
        contract::of(contract::names::SCHEMA_STORE)
    }
    fn type_name(&self) -> String {
        "schema_store".into()
    }
    fn get(&self) -> Value {
        match self.state() {
            Ok(s) => serde_json::to_value(s).expect("store states serialize"),
            Err(e) => {
                serde_json::json!({ "dir": self.store.dir().display().to_string(), "error": e.to_string() })
            }
        }
    }
    fn replace(&mut self, state: Value) -> Result<(), ServiceError> {
        let request: StoreRequest = serde_json::from_value(state).map_err(|e| {
            ServiceError::invalid_state(format!(
                "the store takes {{\"save\": <schema>}} or {{\"remove\": name}}: {e}"
            ))
        })?;
        match request {
            StoreRequest::Save(schema) => self.store.save(&schema).map(|_| ()),
            StoreRequest::Remove(name) => self.store.remove(&name),
        }
        .map_err(ServiceError::invalid_state)
    }
    fn update(&mut self, patch: Value) -> Result<(), ServiceError> {
        self.replace(patch)
    }
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Err(ServiceError::forbidden(
            "the schema store belongs to its node: a client cannot drop it",
        ))
    }
}

/// Serves `store` on `node` as `cb/<node>/memory/schemas`; dropping the handle withdraws it.
pub fn serve_store(node: &Arc<Node>, store: SchemaStore) -> Result<ServiceHandle, NodeError> {
    node.serve(
        ServiceKind::Memory.as_str(),
        "schemas",
        StoreService { store },
    )
}
