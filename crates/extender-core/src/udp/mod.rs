//! The UDP bridge between the runtime and the plant (hardware I/O or the
//! simulator served by `extender-rt plant-server`), protocol version 4: n joints
//! (the one-joint extender, or an n-joint arm), the joint count in the handshake.
//! Frame layout and session rules: `docs/udp-protocol.md`. All fields
//! little-endian, datagrams sized by the session's shape (88 bytes for one joint),
//! each sealed with HMAC-SHA256.
//!
//! What keeps a hostile or broken peer from driving the plant:
//! - a **session**: the host's hello carries a random 64-bit id (OS CSPRNG); the
//!   plant accepts commands only with that id and from that address, and a new
//!   hello takes over only after the session has been silent for the timeout;
//! - a **two-step hello**: the plant answers a hello with a stateless cookie
//!   ([`CookieJar`]: a MAC of the sender's address, the session id and the time)
//!   and binds only on a second hello carrying it, for an id not bound before, so
//!   a recorded hello is worthless and a hello flood neither binds nor locks out;
//! - **authentication**: HMAC-SHA256 with a pre-shared key over every datagram,
//!   verified in constant time (required off loopback);
//! - **replay protection**: sequence numbers must increase, within a bounded
//!   jump ([`SeqWindow`]), so a replayed datagram is stale and one forged frame
//!   with seq 2^64−1 cannot lock out the frames after it;
//! - **bounded waits**: the hello is retried a bounded number of times, and a
//!   plant silent for longer than `dead_after` fails every later read at once
//!   (the runtime trips), so lock-step against a dead plant ends quickly;
//! - the plant's **status fault bit** fails the read (the runtime trips).
//!
//! The host side ([`UdpIo`]) never blocks in real-time mode: each sample it
//! drains the socket and keeps the newest valid frame. In as-fast-as-possible
//! mode it waits up to a timeout for the next frame, so a lock-step plant server
//! reproduces the in-process simulation exactly. Nothing is allocated per sample.
//!
//! The plant server ([`serve`]) is lock-step: each accepted command advances
//! the simulator by one period and answers with the next frame, optionally
//! dropping a fraction of frames and delaying the rest (for robustness tests).
//!
//! Layers: [`protocol`] (datagrams, keys, the sequence window) depends on nothing
//! but [`crate::io`]; [`client`] (the host's [`UdpIo`]) on the protocol and
//! [`crate::io`]; [`server`] (the lock-step [`serve`]) on the protocol, the
//! simulator and [`crate::io`]. Neither side knows the runtime.

pub mod client;
pub mod protocol;
pub mod server;
mod socket;

pub use crate::io::PlantFailure;
pub use client::{random_session_id, ConnectError, UdpConfig, UdpIo, UdpStats};
pub use protocol::*;
pub use server::{
    bind_server, serve, serve_plant, ServeError, ServeOptions, ServeStats, ServedPlant,
};

#[cfg(test)]
mod tests;
