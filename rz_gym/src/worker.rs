//! The worker process: spawned in its own process group (a Ctrl-C to the learner's terminal
//! reaches the learner, which closes the worker), stdout read by a thread so every request has
//! a deadline, stderr kept (its tail goes into the error when the worker dies). The worker
//! exits on end of stdin, so a learner killed with SIGKILL leaves no Python process behind.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::Duration;

use crate::error::GymError;
use crate::protocol::{Hello, OP_CLOSE, reply_header, request};

/// What the reader thread hands over: a handshake line, a reply frame, or the end.
enum Frame {
    Line(String),
    Reply(u8, Vec<u8>),
    End,
}

/// How to start a worker.
#[derive(Clone, Debug)]
pub struct WorkerCommand {
    /// The venv's Python.
    pub python: PathBuf,
    /// Arguments after `-m rz_sim_bridge.vecworker`.
    pub args: Vec<String>,
    /// Extra PYTHONPATH entries (prepended).
    pub python_path: Vec<PathBuf>,
    /// The environment id (for messages).
    pub env_id: String,
}

/// A running worker.
pub struct Worker {
    env_id: String,
    child: Child,
    stdin: Option<ChildStdin>,
    rx: Receiver<Frame>,
    stderr: Arc<Mutex<VecDeque<String>>>,
    timeout: Duration,
}

const STDERR_LINES: usize = 30;

impl Worker {
    /// Starts the worker and reads its handshake (within `timeout`).
    pub fn start(cmd: &WorkerCommand, timeout: Duration) -> Result<(Self, Hello), GymError> {
        let mut c = Command::new(&cmd.python);
        c.arg("-m").arg("rz_sim_bridge.vecworker").args(&cmd.args);
        if !cmd.python_path.is_empty() {
            let mut paths: Vec<PathBuf> = cmd.python_path.clone();
            if let Some(old) = std::env::var_os("PYTHONPATH") {
                paths.extend(std::env::split_paths(&old));
            }
            if let Ok(joined) = std::env::join_paths(paths) {
                c.env("PYTHONPATH", joined);
            }
        }
        c.stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .process_group(0);
        let mut child = c.spawn().map_err(|source| GymError::Spawn {
            env_id: cmd.env_id.clone(),
            python: cmd.python.display().to_string(),
            source,
        })?;
        let (stdin, stdout, err) = (child.stdin.take(), child.stdout.take(), child.stderr.take());
        let stderr = Arc::new(Mutex::new(VecDeque::new()));
        if let Some(err) = err {
            keep_tail(err, Arc::clone(&stderr));
        }
        let (tx, rx) = channel();
        if let Some(out) = stdout {
            thread::spawn(move || read_frames(out, &tx));
        }
        let mut w = Self {
            env_id: cmd.env_id.clone(),
            child,
            stdin,
            rx,
            stderr,
            timeout,
        };
        let hello = w.hello()?;
        Ok((w, hello))
    }

    fn hello(&mut self) -> Result<Hello, GymError> {
        let line = match self.rx.recv_timeout(self.timeout) {
            Ok(Frame::Line(l)) => l,
            Ok(_) | Err(RecvTimeoutError::Disconnected) => return Err(self.died("start")),
            Err(RecvTimeoutError::Timeout) => return Err(self.timed_out("start")),
        };
        let hello: Hello = serde_json::from_str(&line).map_err(|e| GymError::Handshake {
            env_id: self.env_id.clone(),
            reason: format!("{e}: {line}"),
        })?;
        if let Some(reason) = hello.error.clone() {
            return Err(GymError::Refused {
                env_id: self.env_id.clone(),
                reason,
            });
        }
        Ok(hello)
    }

    /// Sets the per-request deadline.
    pub fn set_timeout(&mut self, t: Duration) {
        self.timeout = t;
    }

    /// Sends a request and waits for its reply (`Ok` payload, or the worker's error).
    pub fn call(
        &mut self,
        op: u8,
        name: &'static str,
        payload: &[u8],
    ) -> Result<Vec<u8>, GymError> {
        let frame = request(op, payload);
        let sent = match self.stdin.as_mut() {
            Some(s) => s.write_all(&frame).and_then(|()| s.flush()),
            None => Err(std::io::Error::other("stdin closed")),
        };
        if sent.is_err() {
            return Err(self.died(name));
        }
        match self.rx.recv_timeout(self.timeout) {
            Ok(Frame::Reply(0, body)) => Ok(body),
            Ok(Frame::Reply(_, body)) => Err(GymError::Env {
                env_id: self.env_id.clone(),
                op: name,
                message: String::from_utf8_lossy(&body).into_owned(),
            }),
            Ok(Frame::Line(l)) => Err(GymError::Protocol {
                env_id: self.env_id.clone(),
                reason: format!("unexpected text from the worker during {name}: {l}"),
            }),
            Ok(Frame::End) | Err(RecvTimeoutError::Disconnected) => Err(self.died(name)),
            Err(RecvTimeoutError::Timeout) => Err(self.timed_out(name)),
        }
    }

    /// The error for a worker whose output ended.
    fn died(&mut self, op: &'static str) -> GymError {
        let status = match wait_briefly(&mut self.child) {
            Some(s) => s.to_string(),
            None => "still running, output closed".into(),
        };
        GymError::Died {
            env_id: self.env_id.clone(),
            op,
            status,
            stderr: self.stderr_tail(),
        }
    }

    fn timed_out(&mut self, op: &'static str) -> GymError {
        self.kill();
        GymError::Timeout {
            env_id: self.env_id.clone(),
            op,
            timeout: self.timeout,
        }
    }

    /// The last lines the worker wrote to stderr.
    pub fn stderr_tail(&self) -> String {
        self.stderr
            .lock()
            .map(|q| q.iter().cloned().collect::<Vec<_>>().join("\n"))
            .unwrap_or_default()
    }

    /// The worker's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Asks the worker to close its envs and exit; kills it if it does not within 5 s.
    pub fn close(&mut self) {
        if let Some(mut s) = self.stdin.take() {
            let _ = s
                .write_all(&request(OP_CLOSE, &[]))
                .and_then(|()| s.flush());
        }
        if wait_for(&mut self.child, Duration::from_secs(5)).is_none() {
            self.kill();
        }
    }

    /// Kills the worker's whole process group (the vector env's subprocesses too).
    fn kill(&mut self) {
        let pgid = self.child.id();
        // The group id is the worker's pid (process_group(0)); `kill -KILL -PGID`.
        let _ = Command::new("kill")
            .args(["-KILL", "--", &format!("-{pgid}")])
            .stderr(Stdio::null())
            .status();
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.stdin = None;
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.close();
    }
}

fn wait_for(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let step = Duration::from_millis(20);
    let mut waited = Duration::ZERO;
    loop {
        if let Ok(Some(s)) = child.try_wait() {
            return Some(s);
        }
        if waited >= limit {
            return None;
        }
        thread::sleep(step);
        waited += step;
    }
}

fn wait_briefly(child: &mut Child) -> Option<std::process::ExitStatus> {
    wait_for(child, Duration::from_millis(500))
}

/// Reads the handshake line, then frames, until the end.
fn read_frames(out: impl Read, tx: &std::sync::mpsc::Sender<Frame>) {
    let mut r = BufReader::new(out);
    let mut line = String::new();
    match r.read_line(&mut line) {
        Ok(0) | Err(_) => {
            let _ = tx.send(Frame::End);
            return;
        }
        Ok(_) => {
            if tx.send(Frame::Line(line.trim_end().to_string())).is_err() {
                return;
            }
        }
    }
    loop {
        let mut head = [0u8; 5];
        if r.read_exact(&mut head).is_err() {
            let _ = tx.send(Frame::End);
            return;
        }
        let (status, n) = reply_header(head);
        let mut body = vec![0u8; n];
        if r.read_exact(&mut body).is_err() {
            let _ = tx.send(Frame::End);
            return;
        }
        if tx.send(Frame::Reply(status, body)).is_err() {
            return;
        }
    }
}

/// Keeps the last lines of the worker's stderr.
fn keep_tail(err: impl Read + Send + 'static, tail: Arc<Mutex<VecDeque<String>>>) {
    thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            if let Ok(mut q) = tail.lock() {
                if q.len() == STDERR_LINES {
                    q.pop_front();
                }
                q.push_back(line);
            }
        }
    });
}
