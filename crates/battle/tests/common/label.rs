//! Helpers of the `battle label` tests: a raw HTTP/1.1 client, starting the server and the
//! tiny waiting `battle pbrl` run.

use envs::{Env, Info};
use pbrl::QueryBatch;
use rand::{RngExt, SeedableRng};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A response: status, headers (lower-case names) and body.
pub struct Http {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Http {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {}", self.text()))
    }
}

/// One request on a fresh connection (`Connection: close`); `target` is sent as given, so
/// tests can send paths no browser would.
pub fn http(addr: &str, method: &str, target: &str, body: &[u8]) -> Http {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let head = format!(
        "{method} {target} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: \
         application/x-www-form-urlencoded\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).unwrap();
    s.write_all(body).unwrap();
    // Read the head, then the body by its length (a server may keep the connection open).
    let mut raw = Vec::new();
    let mut buf = [0u8; 8192];
    let split = loop {
        if let Some(p) = raw.windows(4).position(|w| w == b"\r\n\r\n") {
            break p;
        }
        let n = s.read(&mut buf).unwrap();
        assert!(n > 0, "the connection closed before the response head");
        raw.extend_from_slice(&buf[..n]);
    };
    let head = String::from_utf8_lossy(&raw[..split]).into_owned();
    let mut lines = head.split("\r\n");
    let status: u16 = lines
        .next()
        .unwrap()
        .split(' ')
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_owned()))
        .collect();
    let mut body = raw[split + 4..].to_vec();
    let length = headers
        .iter()
        .find(|(k, _)| k == "content-length")
        .and_then(|(_, v)| v.parse::<usize>().ok());
    let chunked = headers
        .iter()
        .any(|(k, v)| k == "transfer-encoding" && v.contains("chunked"));
    if let Some(len) = length {
        while body.len() < len {
            let n = s.read(&mut buf).unwrap();
            assert!(n > 0, "the connection closed before the body's end");
            body.extend_from_slice(&buf[..n]);
        }
        body.truncate(len);
    } else if chunked {
        while !body.windows(5).any(|w| w == b"0\r\n\r\n") {
            let n = s.read(&mut buf).unwrap();
            if n == 0 {
                break;
            }
            body.extend_from_slice(&buf[..n]);
        }
        let mut out = Vec::new();
        let mut rest = &body[..];
        loop {
            let nl = rest.windows(2).position(|w| w == b"\r\n").unwrap();
            let n = usize::from_str_radix(std::str::from_utf8(&rest[..nl]).unwrap().trim(), 16)
                .unwrap();
            if n == 0 {
                break;
            }
            out.extend_from_slice(&rest[nl + 2..nl + 2 + n]);
            rest = &rest[nl + 4 + n..];
        }
        body = out;
    } else {
        s.read_to_end(&mut body).unwrap();
    }
    Http {
        status,
        headers,
        body,
    }
}

/// A running `battle label`: the child, its address (`127.0.0.1:PORT`) and token.
pub struct LabelServer {
    pub child: Child,
    pub addr: String,
    pub token: String,
    pub url: String,
}

impl Drop for LabelServer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `battle label --run RUN --port 0` and reads the URL it prints.
pub fn start_label(run: &Path) -> LabelServer {
    let mut child = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["label", "--port", "0", "--run"])
        .arg(run)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no URL in `{line}`"))
        .to_owned();
    let rest = url.strip_prefix("http://").unwrap();
    let (addr, query) = rest.split_once('/').unwrap();
    let token = query.strip_prefix("?t=").unwrap().to_owned();
    LabelServer {
        child,
        addr: addr.to_owned(),
        token,
        url,
    }
}

/// Polls `f` every 50 ms until it returns `Some`, at most `secs` seconds.
pub fn wait_for<T>(secs: u64, what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(
            start.elapsed() < Duration::from_secs(secs),
            "timed out after {secs} s waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `battle pbrl` on pendulum at a tiny size, waiting for its labels: one round of 4 queries at
/// step 400 (the whole budget), 600 steps, a checkpoint every 200.
pub fn waiting_pbrl(out: &Path, labels: &Path, wait: bool) -> Command {
    let sets = [
        "classic.num_seed_steps=200",
        "classic.num_unsup_steps=200",
        "classic.num_interact=1000",
        "classic.reward_batch=4",
        "classic.large_batch=2",
        "classic.reset_update=5",
        "classic.eval_frequency=1000",
        "classic.sac.hidden_dim=16",
        "classic.sac.batch_size=32",
        "classic.reward_model.hidden_dim=16",
        "classic.reward_model.max_epochs=5",
        "eval_episodes=1",
        "checkpoint.every=200",
        "telemetry.every=0",
    ];
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args(["pbrl", "--task", "pendulum", "--feedback", "4"])
        .args(["--steps", "600", "--seed", "0"])
        .arg("--teacher")
        .arg(format!("file:{}", labels.display()))
        .arg("--out")
        .arg(out)
        .args(["--set", &format!("teacher_wait={wait}")]);
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd.env_remove("BATTLE_TEST_EXIT_AT_STEP")
        .env_remove("BATTLE_TEST_RAISE");
    cmd
}

/// The labels file's lines as (query_id, label) with the given run id.
pub fn label_lines(labels: &Path) -> Vec<(Option<String>, u64, serde_json::Value)> {
    std::fs::read_to_string(labels)
        .unwrap_or_default()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                v["run_id"].as_str().map(str::to_owned),
                v["query_id"].as_u64().unwrap(),
                v["label"].clone(),
            )
        })
        .collect()
}

/// The pending file's query ids.
pub fn pending_ids(pending: &Path) -> Vec<u64> {
    std::fs::read_to_string(pending)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| v["query_id"].as_u64())
        .collect()
}

/// A run dir of `task` whose config names a `file:` teacher, and 3 pending queries (ids 0..3,
/// round 0) of random-action segments of `len` steps; returns the labels file.
pub fn fixture_run(dir: &Path, task: &str, len: usize) -> std::path::PathBuf {
    let run = dir.join("run");
    std::fs::create_dir_all(&run).unwrap();
    let labels = dir.join("labels.jsonl");
    std::fs::write(
        run.join("config.toml"),
        format!(
            "task = \"{task}\"\nseed = 3\nfeedback = 40\nteacher = \"file:{}\"\nteacher_wait = true\n",
            labels.display()
        ),
    )
    .unwrap();
    let mut env = envs::make(task, &envs::EnvOptions::default()).unwrap();
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut b = QueryBatch::new(len, od, ad);
    let (mut obs, mut info) = (vec![0.0; od], Info::new());
    for i in 0..3u64 {
        for side in 0..2 {
            env.reset(Some(i * 2 + side as u64), &mut obs, &mut info)
                .unwrap();
            b.starts[side].push(0);
            for _ in 0..len {
                let a: Vec<f32> = (0..ad).map(|_| rng.random_range(-1.0f32..1.0)).collect();
                b.obs[side].extend_from_slice(&obs);
                b.act[side].extend_from_slice(&a);
                b.reward[side].push(0.0);
                env.step(&a, &mut obs, &mut info).unwrap();
            }
        }
        b.ids.push(i);
    }
    let run_id = pbrl::run_id(&run, 3);
    pbrl::write_pending_queries(
        &pbrl::pending_path(&labels),
        Some(&run_id),
        Some(0),
        &b,
        &[0, 1, 2],
    )
    .unwrap();
    labels
}

/// A child process killed when dropped (a failing test leaves no run behind).
pub struct Killed(pub Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
