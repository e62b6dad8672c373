//! `plant-server`: the simulator served over UDP, lock-step.

use super::args::{auth_from, ServeArgs};
use extender_core::runtime::install_stop_handler;
use extender_core::udp::{bind_server, serve, ServeOptions};
use std::io::Write as _;
use std::net::SocketAddr;

pub(super) fn cmd_serve(a: ServeArgs) -> Result<(), String> {
    let listen: SocketAddr = a.listen.parse().map_err(|_| {
        format!(
            "--listen is `{}`; expected IP:PORT such as 127.0.0.1:9000",
            a.listen
        )
    })?;
    if !(0.0..1.0).contains(&a.drop) {
        return Err(format!(
            "--drop is {}; expected a fraction in [0, 1)",
            a.drop
        ));
    }
    if !(a.delay_ms >= 0.0 && a.delay_ms <= 1000.0) {
        return Err(format!(
            "--delay-ms is {}; expected 0..=1000 ms",
            a.delay_ms
        ));
    }
    if !(a.session_timeout_ms > 0.0 && a.session_timeout_ms <= 3_600_000.0) {
        return Err(format!(
            "--session-timeout-ms is {}; expected a timeout in (0, 3600000] ms",
            a.session_timeout_ms
        ));
    }
    let auth = auth_from(a.key.as_deref())?;
    let cfg = a.sim.config()?;
    let (sock, local) = bind_server(listen, auth.is_keyed()).map_err(|e| e.to_string())?;
    // The port line is how scripts find a port-0 server.
    println!("listening on {local}");
    let _ = std::io::stdout().flush();
    let opts = ServeOptions {
        drop_prob: a.drop,
        delay_ns: (a.delay_ms * 1e6) as u64,
        seed: a.drop_seed,
        silence_after: a.silence_after,
        fault_after: a.fault_after,
        once: a.once,
        auth,
        session_timeout_ns: (a.session_timeout_ms * 1e6) as u64,
        ..Default::default()
    };
    let stop = install_stop_handler();
    let st = serve(&sock, &cfg, &opts, stop).map_err(|e| e.to_string())?;
    println!(
        "served {} session(s): {} commands, {} frames sent, {} dropped, {} bad datagrams, \
         {} bad tags, {} hellos refused, {} challenges, {} bad cookies, {} wrong session, \
         {} stale, {} out of window, {} of another protocol version",
        st.sessions,
        st.commands,
        st.sent,
        st.dropped,
        st.bad,
        st.bad_auth,
        st.hello_refused,
        st.challenges,
        st.bad_cookie,
        st.wrong_session,
        st.stale,
        st.out_of_window,
        st.old_version
    );
    Ok(())
}
