//! `plant-server`: the simulator served over UDP, lock-step.

use super::args::{auth_from, ServeArgs};
use extender_core::arm::kinematics::PlanarKinematics;
use extender_core::arm::model_file;
use extender_core::arm_loop::udp_io::ServedArm;
use extender_core::runtime::install_stop_handler;
use extender_core::udp::{bind_server, serve, serve_plant, ServeOptions};
use std::io::Write as _;
use std::net::SocketAddr;
use std::path::Path;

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
    let mut arm = match a.plant.as_deref() {
        None => None,
        Some(p) => Some(served_arm(&a, p)?),
    };
    let cfg = a.sim.config();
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
    let st = match arm.as_mut() {
        Some(arm) => serve_plant(&sock, arm, &opts, stop),
        None => serve(&sock, &cfg?, &opts, stop),
    }
    .map_err(|e| e.to_string())?;
    println!(
        "served {} session(s): {} commands, {} frames sent, {} dropped, {} bad datagrams, \
         {} bad tags, {} hellos refused, {} challenges, {} bad cookies, {} wrong session, \
         {} stale, {} out of window, {} of another protocol version, {} hellos of another joint count",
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
        st.old_version,
        st.shape_refused
    );
    Ok(())
}

/// `--plant arm:MODEL.json`: the simulated arm of a model file, as `run --plant arm:`
/// simulates it (`run_arm::arm_world`), at 1 kHz.
fn served_arm(a: &ServeArgs, plant: &str) -> Result<ServedArm, String> {
    let path = plant.strip_prefix("arm:").ok_or_else(|| {
        format!(
            "--plant is `{plant}`; expected arm:MODEL.json (or no --plant: the one-joint extender)"
        )
    })?;
    let mf = model_file::from_path(Path::new(path)).map_err(|e| format!("--plant arm: {e}"))?;
    let kin = PlanarKinematics::new(mf.model.description(), path)
        .map_err(|e| format!("--plant arm: {e}"))?;
    let world = super::run_arm::arm_world(&a.sim, &a.push, a.person.as_deref(), &mf, &kin)?;
    ServedArm::new(world, 1e-3).ok_or_else(|| {
        format!(
            "--plant arm: {path}: {} joints; the UDP bridge carries 1..={} joints",
            mf.model.dof(),
            extender_core::udp::MAX_JOINTS
        )
    })
}
