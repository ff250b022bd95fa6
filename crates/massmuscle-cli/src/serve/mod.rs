//! `massmuscle serve`: a local web explorer of the chain. One page (its
//! assets embedded in the binary: no Node, no build step) and a small JSON
//! API on the same library and the same code path as `simulate --json`
//! (docs/explorer.md).
//!
//! Bounds, so that a page left open (or a script) cannot take the machine:
//! a fixed pool of worker threads answers requests; a request body is at
//! most [`MAX_BODY_BYTES`]; at most `--max-runs` simulations or sweeps run
//! at once and any beyond are refused at once with 429 (never queued); a
//! run whose work estimate exceeds [`WORK_LIMIT_SECONDS`] is refused before
//! it starts, and one still running after `--max-seconds` is cancelled.

mod api;

use clap::Args;
use massmuscle::solve::Cancel;
use massmuscle::Error;
use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Largest request body accepted, bytes (an uploaded table included).
pub const MAX_BODY_BYTES: usize = 2 << 20;

/// Largest work estimate (`study::limits::estimate_seconds`, s) of one run
/// the explorer starts: it is for exploring, the CLI for long runs.
pub const WORK_LIMIT_SECONDS: f64 = 60.0;

/// Most points of one sweep.
pub const MAX_SWEEP_POINTS: usize = 48;

/// Arguments of `massmuscle serve`.
#[derive(Args)]
pub struct ServeArgs {
    /// Port to listen on (0: any free port; the address is printed).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// Address to listen on. Only 127.0.0.1 (the default) keeps the
    /// explorer to this machine; another address lets anyone who reaches
    /// it run simulations here.
    #[arg(long, default_value = "127.0.0.1")]
    host: IpAddr,
    /// Open the page in the default web browser (xdg-open, open or start).
    #[arg(long)]
    open: bool,
    /// Simulations (or sweeps) run at once; more are refused with HTTP 429
    /// (default: one per core).
    #[arg(long, value_name = "N")]
    max_runs: Option<usize>,
    /// Longest wall time of one run or sweep, s; one still running then is
    /// cancelled (HTTP 504).
    #[arg(long, value_name = "S", default_value_t = 120.0)]
    max_seconds: f64,
}

/// A run in progress: its cancel flag, its deadline, and whether the
/// deadline (rather than the user) cancelled it.
struct Running {
    /// Which slot holds it (an id may be reused by a newer run).
    serial: u64,
    cancel: Cancel,
    deadline: Instant,
    timed_out: Arc<AtomicBool>,
}

/// What every worker shares.
pub(crate) struct State {
    max_runs: usize,
    max_seconds: f64,
    active: AtomicUsize,
    runs: Mutex<HashMap<String, Running>>,
    next_id: AtomicU64,
}

/// A held run slot; dropping it frees the slot and forgets the run.
pub(crate) struct Slot<'a> {
    state: &'a State,
    id: String,
    serial: u64,
    /// The run's cancel flag (set by `/api/cancel` or the deadline).
    pub cancel: Cancel,
    timed_out: Arc<AtomicBool>,
}

impl Slot<'_> {
    /// Whether the deadline cancelled the run.
    pub fn timed_out(&self) -> bool {
        self.timed_out.load(Ordering::Relaxed)
    }
}

impl Drop for Slot<'_> {
    fn drop(&mut self) {
        if let Ok(mut runs) = self.state.runs.lock() {
            // Only this slot's entry: a newer run may have taken the id.
            if runs.get(&self.id).is_some_and(|r| r.serial == self.serial) {
                runs.remove(&self.id);
            }
        }
        self.state.active.fetch_sub(1, Ordering::AcqRel);
    }
}

impl State {
    fn new(max_runs: usize, max_seconds: f64) -> Self {
        State {
            max_runs,
            max_seconds,
            active: AtomicUsize::new(0),
            runs: Mutex::new(HashMap::new()),
            next_id: AtomicU64::new(1),
        }
    }

    /// A run slot for run `id` (the page's, or a fresh one), or `None`
    /// when `max_runs` are already running.
    pub(crate) fn try_slot(&self, id: Option<String>) -> Option<Slot<'_>> {
        let mut n = self.active.load(Ordering::Acquire);
        loop {
            if n >= self.max_runs {
                return None;
            }
            match self
                .active
                .compare_exchange(n, n + 1, Ordering::AcqRel, Ordering::Acquire)
            {
                Ok(_) => break,
                Err(now) => n = now,
            }
        }
        let serial = self.next_id.fetch_add(1, Ordering::Relaxed);
        let id = id.unwrap_or_else(|| format!("server-{serial}"));
        let cancel = Cancel::new();
        let timed_out = Arc::new(AtomicBool::new(false));
        let running = Running {
            serial,
            cancel: cancel.clone(),
            deadline: Instant::now() + Duration::from_secs_f64(self.max_seconds),
            timed_out: timed_out.clone(),
        };
        if let Ok(mut runs) = self.runs.lock() {
            // A reused id cancels the older run: the page only wants its latest.
            if let Some(old) = runs.insert(id.clone(), running) {
                old.cancel.cancel();
            }
        }
        Some(Slot {
            state: self,
            id,
            serial,
            cancel,
            timed_out,
        })
    }

    /// Cancels run `id`; whether it was running.
    pub(crate) fn cancel(&self, id: &str) -> bool {
        match self.runs.lock() {
            Ok(runs) => runs.get(id).map(|r| r.cancel.cancel()).is_some(),
            Err(_) => false,
        }
    }

    /// Cancels every run past its deadline.
    fn enforce_deadlines(&self) {
        let now = Instant::now();
        if let Ok(runs) = self.runs.lock() {
            for r in runs.values().filter(|r| r.deadline <= now) {
                r.timed_out.store(true, Ordering::Relaxed);
                r.cancel.cancel();
            }
        }
    }

    /// The runs holding slots now.
    pub(crate) fn running(&self) -> usize {
        self.active.load(Ordering::Acquire)
    }

    /// The run limit (for messages).
    pub(crate) fn max_runs(&self) -> usize {
        self.max_runs
    }

    /// The wall-time limit of one run, s.
    pub(crate) fn max_seconds(&self) -> f64 {
        self.max_seconds
    }
}

/// Runs the server until the process is stopped.
pub fn serve(args: &ServeArgs) -> Result<(), Error> {
    let max_runs = massmuscle::study::limits::jobs(args.max_runs).map_err(|mut e| {
        e.field = "max-runs".into();
        e
    })?;
    if !(args.max_seconds.is_finite() && (0.1..=86_400.0).contains(&args.max_seconds)) {
        return Err(massmuscle::ConfigError::new(
            "max-seconds",
            args.max_seconds,
            "0.1 to 86400 s",
        )
        .into());
    }
    let addr = SocketAddr::new(args.host, args.port);
    let server = tiny_http::Server::http(addr)
        .map_err(|e| Error::Other(format!("cannot listen on {addr}: {e}")))?;
    let bound = server.server_addr().to_ip().unwrap_or(addr);
    let url = format!("http://{bound}/");
    println!("massmuscle explorer listening on {url} (Ctrl-C stops it)");
    if !args.host.is_loopback() {
        eprintln!(
            "warning: listening on {} lets anyone who reaches this address run simulations here",
            args.host
        );
    }
    let server = Arc::new(server);
    let state = Arc::new(State::new(max_runs, args.max_seconds));
    // The deadline watchdog.
    {
        let state = state.clone();
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(100));
            state.enforce_deadlines();
        });
    }
    // More workers than runs, so that a refusal (429), the page and the
    // keys are answered while every run slot is busy.
    let workers = max_runs + 4;
    let handles: Vec<_> = (0..workers)
        .map(|_| {
            let (server, state) = (server.clone(), state.clone());
            std::thread::spawn(move || {
                while let Ok(request) = server.recv() {
                    api::handle(&state, request);
                }
            })
        })
        .collect();
    if args.open {
        open_browser(&url);
    }
    for h in handles {
        let _ = h.join();
    }
    Ok(())
}

/// Opens `url` in the desktop's browser; a failure is only reported.
fn open_browser(url: &str) {
    let program = if cfg!(target_os = "macos") {
        "open"
    } else if cfg!(windows) {
        "explorer"
    } else {
        "xdg-open"
    };
    match std::process::Command::new(program)
        .arg(url)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
    {
        // Reaped on its own thread, so that it leaves no zombie.
        Ok(mut child) => {
            std::thread::spawn(move || child.wait());
        }
        Err(e) => eprintln!("could not open a browser ({program}: {e}); open {url} yourself"),
    }
}
