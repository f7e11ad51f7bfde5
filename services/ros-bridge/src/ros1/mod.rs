//! ROS 1: the message types (generated from Debian's `.msg` files) and the node that carries
//! them to and from tapmap's keys.

mod node;
// Generated code: lint it as roslibrust's codegen writes it, not as ours.
#[allow(
    clippy::all,
    clippy::pedantic,
    unused_imports,
    non_snake_case,
    dead_code
)]
pub mod msgs;

pub(crate) use node::run;
