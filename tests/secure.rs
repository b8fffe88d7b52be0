//! The security profile of `docs/DEPLOY.md`, with the configuration files of `deploy/secure`:
//! `cb router` taking mutual TLS only, a user name and password from every client, and access
//! control; `cb sim dexter` through it as a robot; clients in this process as a controller and
//! as a reader. Certificates, keys and passwords are made by the test in a directory of its own
//! (none is committed); the committed files are used as they are, with their certificate paths
//! and passwords filled in.
//!
//! Hermetic: TCP on loopback only, multicast scouting off, every wait bounded, every child
//! killed by a guard when the test ends.

use std::collections::hash_map::RandomState;
use std::hash::{BuildHasher, Hasher};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use cb_runtime::node::{Mode, Node, NodeConfig};
use cb_runtime::wire::{Operation, Uri};
use cb_testkit::{bounded, free_port};
use rcgen::{
    BasicConstraints, Certificate, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa,
    KeyPair, KeyUsagePurpose,
};
use serde_json::{Value, json};

mod common;
use common::cb;

const LIMIT: Duration = Duration::from_secs(30);
const IDENTITIES: [&str; 3] = ["robot", "controller", "reader"];

/// A certificate authority, a router certificate for `localhost` and `127.0.0.1`, one client
/// certificate per identity (its common name), and the router's credentials file, in `dir`.
/// Returns each identity's password.
fn make_pki(dir: &Path) -> Vec<(&'static str, String)> {
    std::fs::create_dir_all(dir).unwrap();
    let write = |name: &str, text: &str| std::fs::write(dir.join(name), text).unwrap();
    let mut ca = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name
        .push(DnType::CommonName, "controlbasis test CA");
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let ca_key = KeyPair::generate().unwrap();
    let ca_cert = ca.self_signed(&ca_key).unwrap();
    write("ca.pem", &ca_cert.pem());
    let issue = |name: &str, hosts: Vec<String>| {
        let mut params = CertificateParams::new(hosts).unwrap();
        params.distinguished_name.push(DnType::CommonName, name);
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        let key = KeyPair::generate().unwrap();
        let cert: Certificate = params.signed_by(&key, &ca_cert, &ca_key).unwrap();
        write(&format!("{name}.pem"), &cert.pem());
        write(&format!("{name}-key.pem"), &key.serialize_pem());
    };
    issue("router", vec!["localhost".into(), "127.0.0.1".into()]);
    let passwords: Vec<(&str, String)> = IDENTITIES
        .iter()
        .map(|who| {
            issue(who, vec![]);
            let mut h = RandomState::new().build_hasher();
            h.write(who.as_bytes());
            (*who, format!("{:016x}", h.finish()))
        })
        .collect();
    let credentials: String = passwords
        .iter()
        .map(|(who, pw)| format!("{who}:{pw}\n"))
        .collect();
    write("credentials.txt", &credentials);
    passwords
}

/// `deploy/secure/<template>.json5` with its certificate directory and password filled in, and
/// `edit` applied, written to `dir/<out>.json5`.
fn config(
    dir: &Path,
    template: &str,
    password: &str,
    out: &str,
    edit: &dyn Fn(String) -> String,
) -> PathBuf {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("deploy/secure/{template}.json5"));
    let text = std::fs::read_to_string(path).unwrap();
    let text = text
        .replace("/etc/cb/certs", &dir.display().to_string())
        .replace("<password>", password);
    let out = dir.join(format!("{out}.json5"));
    std::fs::write(&out, edit(text)).unwrap();
    out
}

/// A client node of the router at `link` with the Zenoh configuration `file`.
fn client(name: &str, link: &str, file: Option<PathBuf>) -> Result<Node, String> {
    let mut config = NodeConfig::new(name, &[], &[link]);
    config.mode = Mode::Client;
    config.zenoh_config = file;
    config.timeout = Duration::from_secs(2);
    config.open_timeout = Duration::from_secs(10);
    Node::start(&config).map_err(|e| e.to_string())
}

/// `cb args` run to its end (failing the test after `LIMIT`): whether it succeeded, and its
/// output.
fn cb_output(args: &[&str]) -> (bool, String) {
    let mut child = cb(args, Stdio::piped());
    let mut stdout = child.0.stdout.take().expect("piped");
    let reader = std::thread::spawn(move || {
        let mut out = String::new();
        let _ = std::io::Read::read_to_string(&mut stdout, &mut out);
        out
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.0.try_wait().unwrap() {
            break status;
        }
        assert!(start.elapsed() < LIMIT, "cb {args:?} did not finish");
        std::thread::sleep(Duration::from_millis(20));
    };
    (status.success(), reader.join().unwrap())
}

fn uri(kind: &str, name: &str) -> Uri {
    Uri::new("dexter", kind, name).unwrap()
}

/// Dexter's head joints, read by `node` (a sensor get).
fn head(node: &Node) -> Vec<f64> {
    let state = bounded(
        LIMIT,
        "a head reading",
        node.call(&uri("sensor", "head.joints"), Operation::Get),
    )
    .expect("the head joints are readable");
    serde_json::from_value(state["value"].clone()).expect("the head's joints")
}

/// `node` puts head commands toward `target` for a second, as a law would.
fn command_head(node: &Node, target: [f64; 2]) {
    let key = uri("effector", "head").command_key();
    let command = json!({"v": 1, "state": {"command": target}}).to_string();
    bounded(LIMIT, "the command puts", async {
        for _ in 0..20 {
            // A denied put is dropped by the router; the call itself succeeds.
            node.session().put(&key, command.clone()).await.unwrap();
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
}

fn moved(from: &[f64], to: &[f64]) -> f64 {
    from.iter()
        .zip(to)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

#[test]
fn only_authenticated_controllers_command_the_robot_through_a_tls_router() {
    let dir = std::env::temp_dir().join(format!("cb-secure-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let passwords = make_pki(&dir);
    let password = |who: &str| passwords.iter().find(|(w, _)| *w == who).unwrap().1.clone();
    let same = |t: String| t;
    let router_config = config(&dir, "router", "", "router", &same);
    let tls = format!("tls/127.0.0.1:{}", free_port());
    let tcp = tls.replace("tls/", "tcp/");

    let _router = common::router(&tls, Some(&router_config));
    let robot_config = config(&dir, "robot", &password("robot"), "robot", &same);
    let sim = [
        "sim",
        "dexter",
        "--mode",
        "client",
        "--connect",
        &tls,
        "--zenoh-config",
        robot_config.to_str().unwrap(),
    ];
    let _robot = cb(&sim, Stdio::null());

    // Refused at the door: no password, a wrong one, no certificate, plain TCP.
    let reader = |edit: &dyn Fn(String) -> String, out: &str| {
        config(&dir, "reader", &password("reader"), out, edit)
    };
    let no_password = reader(
        &|t| {
            t.replace(
                &format!(
                    "usrpwd: {{ user: \"reader\", password: \"{}\" }},",
                    password("reader")
                ),
                "",
            )
        },
        "no-password",
    );
    let wrong_password = reader(
        &|t| t.replace(&password("reader"), "not-the-password"),
        "wrong",
    );
    let no_certificate = reader(
        &|t| {
            t.lines()
                .filter(|l| {
                    !l.contains("connect_certificate") && !l.contains("connect_private_key")
                })
                .collect::<Vec<_>>()
                .join("\n")
        },
        "no-certificate",
    );
    for (what, file, link) in [
        ("without a password", Some(no_password), &tls),
        ("with a wrong password", Some(wrong_password), &tls),
        ("without a client certificate", Some(no_certificate), &tls),
        ("over plain TCP", None, &tcp),
    ] {
        match client("intruder", link, file) {
            Ok(_) => panic!("a client {what} opened a session"),
            // Refused by the router, not by a configuration this test got wrong.
            Err(e) => assert!(e.starts_with("zenoh: "), "{what}: {e}"),
        }
    }

    // A controller and a reader get in; the reader reads the robot.
    let controller_config = config(
        &dir,
        "controller",
        &password("controller"),
        "controller",
        &same,
    );
    let controller =
        client("ctl", &tls, Some(controller_config.clone())).expect("the controller gets in");
    let reader_config = config(&dir, "reader", &password("reader"), "reader", &same);
    let reader = client("rdr", &tls, Some(reader_config.clone())).expect("the reader gets in");
    let deadline = Instant::now() + LIMIT;
    let start = loop {
        let state = bounded(
            LIMIT,
            "a reading",
            reader.call(&uri("sensor", "head.joints"), Operation::Get),
        );
        match state {
            Ok(s) => break serde_json::from_value::<Vec<f64>>(s["value"].clone()).unwrap(),
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(100)),
            Err(e) => panic!("the reader never read the head: {e}"),
        }
    };
    let frame = uri("robot", "dexter").packed_frame_key();
    bounded(LIMIT, "a frame for the reader", async {
        let frames = reader.session().declare_subscriber(&frame).await.unwrap();
        frames.recv_async().await.expect("a frame");
    });

    // The reader's commands, effector update and law start are dropped: the robot stays.
    command_head(&reader, [0.6, 0.3]);
    let update = Operation::Update {
        patch: json!({"command": [0.6, 0.3]}),
    };
    let denied = bounded(
        LIMIT,
        "the reader's update",
        reader.call(&uri("effector", "head"), update.clone()),
    );
    assert!(
        denied.is_err(),
        "the reader updated an effector: {denied:?}"
    );
    let start_law = Operation::Update {
        patch: json!({"start": {"name": "sneak", "law": "hooke(dexter/head.joints, dexter/head.joints, dexter/head)"}}),
    };
    let manager = uri("manager", "laws");
    let denied = bounded(
        LIMIT,
        "the reader's law start",
        reader.call(&manager, start_law),
    );
    assert!(denied.is_err(), "the reader started a law: {denied:?}");
    std::thread::sleep(Duration::from_millis(300));
    let after = head(&controller);
    assert!(
        moved(&start, &after) < 1e-3,
        "the reader moved the head: {start:?} -> {after:?}"
    );
    let laws: Value = bounded(
        LIMIT,
        "the law listing",
        controller.call(&manager, Operation::Get),
    )
    .unwrap();
    assert!(laws["laws"].get("sneak").is_none(), "{laws}");

    // Another's user name with the reader's certificate is not a controller either.
    let borrowed = config(&dir, "reader", &password("controller"), "borrowed", &|t| {
        t.replace("user: \"reader\"", "user: \"controller\"")
    });
    let impostor = client("imp", &tls, Some(borrowed)).expect("its TLS and password are valid");
    command_head(&impostor, [0.6, 0.3]);
    std::thread::sleep(Duration::from_millis(300));
    let after = head(&controller);
    assert!(
        moved(&start, &after) < 1e-3,
        "a reader's certificate commanded the head: {after:?}"
    );

    // The controller's commands move it.
    command_head(&controller, [0.6, 0.3]);
    let deadline = Instant::now() + LIMIT;
    while moved(&start, &head(&controller)) < 0.05 {
        assert!(
            Instant::now() < deadline,
            "the controller's commands never moved the head"
        );
        command_head(&controller, [0.6, 0.3]);
    }

    // The cb commands with the same files: a reader lists the robot, a controller runs a law.
    let with = |args: &[&str], identity: &Path| {
        let net = ["--mode", "client", "--connect", &tls, "--zenoh-config"];
        let identity = identity.to_str().unwrap();
        cb_output(&[args, &net, &[identity]].concat())
    };
    let (ok, out) = with(&["ls"], &reader_config);
    assert!(ok && out.contains("dexter/head.joints"), "{out}");
    let law = "hooke(dexter/head.joints, run/look, dexter/head)";
    let run = ["run", law, "--ref", "look=-0.35,0.95", "--limit", "20"];
    let (ok, out) = with(&run, &controller_config);
    assert!(ok && out.contains("quiescent"), "{out}");
    let _ = std::fs::remove_dir_all(&dir);
}
