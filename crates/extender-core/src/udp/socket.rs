//! The two socket helpers both sides of the bridge share.

use crate::io::IoError;
use std::net::UdpSocket;
use std::os::fd::AsRawFd;

pub(super) fn sock_err(op: impl Into<String>) -> impl FnOnce(std::io::Error) -> IoError {
    let op = op.into();
    move |source| IoError::Socket { op, source }
}

/// Waits until `sock` is readable or `timeout_ns` passes; true if readable.
pub(super) fn wait_readable(sock: &UdpSocket, timeout_ns: u64) -> bool {
    let mut pfd = libc::pollfd {
        fd: sock.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = timeout_ns.div_ceil(1_000_000).min(i32::MAX as u64) as libc::c_int;
    // SAFETY: one valid pollfd for the duration of the call.
    let rc = unsafe { libc::poll(&mut pfd, 1, ms) };
    rc > 0 && (pfd.revents & libc::POLLIN) != 0
}
