//! What a service is: its behaviour ([`Service`]: state as JSON, what it accepts), the error it
//! refuses a state with ([`ServiceError`], carrying the wire's error code), a JSON service checked
//! by a function ([`JsonService`]), and any service as an actix actor ([`ServiceActor`]).

use serde_json::Value;

use crate::wire::{Contract, ErrorBody, ErrorCode, Operation};

/// Why a service refused an operation: the wire's error code and a message for people.
///
/// A refused `replace` or `update` is [`ErrorCode::InvalidState`] (the old state stays); a service
/// may name another code (`internal` when it failed while handling the request).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct ServiceError {
    code: ErrorCode,
    message: String,
}

impl ServiceError {
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }

    /// The new state was refused; the old one stays.
    pub fn invalid_state(message: impl std::fmt::Display) -> Self {
        Self::new(ErrorCode::InvalidState, message.to_string())
    }

    /// The operation is not allowed from a client (a robot's own service refusing `drop`).
    pub fn forbidden(message: impl std::fmt::Display) -> Self {
        Self::new(ErrorCode::Forbidden, message.to_string())
    }

    pub fn code(&self) -> ErrorCode {
        self.code
    }

    pub fn message(&self) -> &str {
        &self.message
    }
}

impl From<ServiceError> for ErrorBody {
    fn from(e: ServiceError) -> Self {
        ErrorBody {
            code: e.code,
            message: e.message,
        }
    }
}

/// A service's behaviour: its state as JSON and what it accepts. Only `get` and `replace` are
/// required; `update` defaults to a JSON merge patch (RFC 7386) of the state through `replace`,
/// so a refused patch leaves the state as it was.
pub trait Service: Send + Sync + 'static {
    fn contract(&self) -> Contract;
    /// The type the service serves, for directory filters (for a sensor, its signal type).
    fn type_name(&self) -> String;
    fn get(&self) -> Value;
    /// Replaces the state; an `Err` refuses it and keeps the old state.
    fn replace(&mut self, state: Value) -> Result<(), ServiceError>;
    fn update(&mut self, patch: Value) -> Result<(), ServiceError> {
        let mut state = self.get();
        merge_patch(&mut state, patch);
        self.replace(state)
    }
    /// Called when a client asks to drop the service; an `Err` refuses (a robot's own services
    /// refuse with [`ErrorCode::Forbidden`]) and the service goes on serving.
    fn on_drop(&mut self) -> Result<(), ServiceError> {
        Ok(())
    }
    /// Whether a drop always succeeds and ends the service (a running law's stop). Its Drop then
    /// runs as the teardown of the service's interleave: after the requests already running,
    /// and nothing after it. A service that may refuse a drop keeps `false`, and its Drop runs
    /// exclusively, as Replace and Update do.
    fn drop_ends(&self) -> bool {
        false
    }
}

/// RFC 7386: objects merge key by key, `null` deletes, anything else replaces.
pub fn merge_patch(target: &mut Value, patch: Value) {
    match patch {
        Value::Object(p) => {
            if !target.is_object() {
                *target = Value::Object(Default::default());
            }
            let t = target.as_object_mut().expect("made an object above");
            for (k, v) in p {
                if v.is_null() {
                    t.remove(&k);
                } else {
                    merge_patch(t.entry(k).or_insert(Value::Null), v);
                }
            }
        }
        other => *target = other,
    }
}

/// Checks a JSON state before it replaces the current one.
type Validate = dyn Fn(&Value) -> Result<(), ServiceError> + Send + Sync;

/// A request to an actix actor that hosts a service: Get, Replace, Update or Drop (the node
/// answers Subscribe and Lookup itself). The actor replies with the state after the operation,
/// or an error body (`invalid_state` for a refused state).
#[derive(Debug, actix::Message)]
#[rtype(result = "Result<Value, ErrorBody>")]
pub struct ServiceRequest(pub Operation);

/// Any [`Service`] as an actix actor.
#[derive(Debug)]
pub struct ServiceActor<S: Service>(pub S);

impl<S: Service + Unpin> actix::Actor for ServiceActor<S> {
    type Context = actix::Context<Self>;
}

impl<S: Service + Unpin> actix::Handler<ServiceRequest> for ServiceActor<S> {
    type Result = Result<Value, ErrorBody>;
    fn handle(&mut self, request: ServiceRequest, _: &mut Self::Context) -> Self::Result {
        apply(&mut self.0, request.0)
    }
}

/// Applies Get, Replace, Update or Drop to a service.
pub(super) fn apply(service: &mut dyn Service, op: Operation) -> Result<Value, ErrorBody> {
    match op {
        Operation::Get => Ok(service.get()),
        Operation::Replace { state } => service
            .replace(state)
            .map(|()| service.get())
            .map_err(ErrorBody::from),
        Operation::Update { patch } => service
            .update(patch)
            .map(|()| service.get())
            .map_err(ErrorBody::from),
        Operation::Drop => service
            .on_drop()
            .map(|()| Value::Null)
            .map_err(ErrorBody::from),
        Operation::Subscribe | Operation::Lookup => Err(ErrorBody {
            code: ErrorCode::Internal,
            message: "subscribe and lookup are answered by the node".into(),
        }),
    }
}

/// A service whose state is a JSON value checked by a validation function.
pub struct JsonService {
    contract: Contract,
    ty: String,
    state: Value,
    validate: Box<Validate>,
}

impl std::fmt::Debug for JsonService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("JsonService")
            .field("contract", &self.contract)
            .field("type", &self.ty)
            .finish()
    }
}

impl JsonService {
    pub fn new(
        contract: Contract,
        ty: impl Into<String>,
        state: Value,
        validate: impl Fn(&Value) -> Result<(), ServiceError> + Send + Sync + 'static,
    ) -> Self {
        Self {
            contract,
            ty: ty.into(),
            state,
            validate: Box::new(validate),
        }
    }
}

impl Service for JsonService {
    fn contract(&self) -> Contract {
        self.contract.clone()
    }
    fn type_name(&self) -> String {
        self.ty.clone()
    }
    fn get(&self) -> Value {
        self.state.clone()
    }
    fn replace(&mut self, state: Value) -> Result<(), ServiceError> {
        (self.validate)(&state)?;
        self.state = state;
        Ok(())
    }
}
