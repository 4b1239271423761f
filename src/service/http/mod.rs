//! The HTTP side of the service: handlers, auth and problem+json errors. Calls into `jobs`.

pub mod api;
pub mod auth;
pub mod drain;
pub mod error;
