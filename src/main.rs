//! The `wavedb` command line: a thin layer over [`wavedb::app`].

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use wavedb::app::{self, AppError, Common};
use wavedb::engine::exec::Status;

#[derive(Parser)]
#[command(
    name = "wavedb",
    version,
    about = "Edit water animation with a database of 2D simulations"
)]
struct Cli {
    /// More log output (-v info, -vv debug).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Only errors.
    #[arg(short, long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Args, Clone)]
struct PipelineArgs {
    /// The pipeline file, e.g. pipelines/quick.toml.
    pipeline: PathBuf,
    /// Override a value: `stages.select.alpha=0.4` (TOML syntax; a sweep allowed). Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    #[command(flatten)]
    cache: CacheArg,
}

#[derive(Args, Clone)]
struct CacheArg {
    /// Cache directory (default ./cache, or $WAVEDB_CACHE).
    #[arg(long, env = "WAVEDB_CACHE", default_value = "cache")]
    cache_dir: PathBuf,
}

#[derive(Subcommand)]
enum Cmd {
    /// Compute what the targets need (default: every sink), reading cached nodes.
    Run {
        #[command(flatten)]
        p: PipelineArgs,
        /// Compute only what this stage needs. Repeatable.
        #[arg(long)]
        target: Vec<String>,
        /// Compute exactly this node (its inputs must be cached) and store it.
        #[arg(long)]
        node: Option<String>,
        /// Threads (default: all cores).
        #[arg(long, short)]
        jobs: Option<usize>,
        /// Print a JSON report on stdout.
        #[arg(long)]
        json: bool,
        /// Output directory (default: the pipeline's `output`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// With --node: refuse (exit 2) unless this binary computes this node recipe.
        #[arg(long, value_name = "HEX", requires = "node")]
        expect_recipe: Option<String>,
        /// With --node: refuse (exit 2) unless this binary computes this node key.
        #[arg(long, value_name = "HEX", requires = "node")]
        expect_key: Option<String>,
        /// With --node: wait up to this many seconds for the inputs to appear in the cache.
        #[arg(long, value_name = "SECS", default_value_t = 0, requires = "node")]
        wait_inputs: u64,
    },
    /// Submit the nodes missing from the cache to a cluster scheduler, one job per node.
    Submit {
        #[command(flatten)]
        p: PipelineArgs,
        /// The scheduler.
        #[arg(long, value_enum)]
        scheduler: SchedulerName,
        /// Submit only what this stage needs. Repeatable.
        #[arg(long)]
        target: Vec<String>,
        /// Slurm partition for every job.
        #[arg(long)]
        partition: Option<String>,
        /// An extra argument for every sbatch call, e.g. `--sbatch-arg=--account=waves`.
        #[arg(long = "sbatch-arg", value_name = "ARG", allow_hyphen_values = true)]
        sbatch_args: Vec<String>,
        /// Print the batch scripts; submit nothing.
        #[arg(long)]
        dry_run: bool,
        /// Directory for the scripts and task logs (default: <output>/slurm).
        #[arg(long)]
        log_dir: Option<PathBuf>,
        /// The wavedb binary the tasks run, on a path every node sees (default: this one).
        #[arg(long, value_name = "PATH")]
        wavedb: Option<PathBuf>,
        /// Print JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Dry run: what is cached and why the rest must run.
    Plan {
        #[command(flatten)]
        p: PipelineArgs,
        /// Plan only what this stage needs. Repeatable.
        #[arg(long)]
        target: Vec<String>,
        /// Print JSON on stdout.
        #[arg(long)]
        json: bool,
        /// Output directory whose files are checked (default: the pipeline's `output`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Show a node's lineage: parameters, inputs with digests, and what changed.
    Explain {
        #[command(flatten)]
        p: PipelineArgs,
        /// Node id, e.g. `select[alpha=0.7]`.
        node: String,
    },
    /// Write a node's output in an open format (computing it first if needed).
    Export {
        #[command(flatten)]
        p: PipelineArgs,
        /// Node id.
        node: String,
        /// Format: see README for each kind's formats.
        #[arg(long)]
        format: String,
        /// Output directory (or file, for single-file formats).
        #[arg(long)]
        out: PathBuf,
    },
    /// Edit the selection in the browser: draw the target, watch the 3D wave, save.
    ///
    /// Serves a local page (docs/editor.md) until interrupted; prints its address with the
    /// token on standard output.
    Edit {
        #[command(flatten)]
        p: PipelineArgs,
        /// The `select` variant to edit, by its sweep values, e.g. `alpha=0.7` (default: the
        /// first).
        #[arg(long)]
        variant: Option<String>,
        /// Port (0: a free one).
        #[arg(long, default_value_t = 0)]
        port: u16,
        /// Address to listen on; anything but a loopback address lets other machines reach
        /// the editor (they still need the token).
        #[arg(long, default_value = "127.0.0.1")]
        bind: std::net::IpAddr,
        /// Do not open a browser.
        #[arg(long)]
        no_open: bool,
        /// Save into this file instead of the pipeline file.
        #[arg(long, value_name = "FILE")]
        save_to: Option<PathBuf>,
    },
    /// Remove the output files of nodes the pipeline no longer has.
    ///
    /// The variants of a narrowed sweep, removed stages: only paths the pipeline's runs wrote
    /// and listed in their manifests, never a current node's, nor one through a symbolic link.
    Clean {
        #[command(flatten)]
        p: PipelineArgs,
        /// Output directory (default: the pipeline's `output`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// List what would be removed; remove nothing.
        #[arg(long)]
        dry_run: bool,
        /// Print JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Inspect and maintain the cache.
    Cache {
        #[command(subcommand)]
        cmd: CacheCmd,
    },
}

/// Schedulers `submit` knows.
#[derive(Clone, Copy, clap::ValueEnum)]
enum SchedulerName {
    /// Slurm (sbatch, squeue).
    Slurm,
}

#[derive(Subcommand)]
enum CacheCmd {
    /// Entries and sizes, per kind.
    Stats {
        #[command(flatten)]
        cache: CacheArg,
        /// JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Read every blob and entry; move what is damaged to the cache's quarantine (the next run
    /// recomputes it) and exit 1 when anything was.
    Verify {
        #[command(flatten)]
        cache: CacheArg,
    },
    /// Remove entries: those the given pipelines do not reach, then least recently used ones
    /// until the store fits --max-size. Always empties the quarantine and removes blobs no entry
    /// names and temporaries of crashed writers, once ten minutes old, and auxiliary files
    /// (warp registrations) not read for 7 days.
    Gc {
        #[command(flatten)]
        cache: CacheArg,
        /// Keep what these pipelines reach. Repeatable.
        #[arg(long)]
        pipeline: Vec<PathBuf>,
        /// `--set` overrides applied to those pipelines.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Largest store size to keep, e.g. 2G.
        #[arg(long)]
        max_size: Option<String>,
    },
}

/// The arguments of the `clean` that matches a run: its pipeline, overrides and output.
fn clean_args(p: &PipelineArgs, out: Option<&std::path::Path>) -> String {
    let mut args = vec![wavedb::submit::sh_quote(&p.pipeline.display().to_string())];
    for s in &p.sets {
        args.push(format!("--set {}", wavedb::submit::sh_quote(s)));
    }
    if let Some(o) = out {
        args.push(format!(
            "--out {}",
            wavedb::submit::sh_quote(&o.display().to_string())
        ));
    }
    args.join(" ")
}

fn common(p: &PipelineArgs) -> Common {
    Common {
        pipeline: p.pipeline.clone(),
        sets: p.sets.clone(),
        cache_dir: p.cache.cache_dir.clone(),
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    // Kernel bugs surface as a one-line node failure, any other panic as one line below;
    // never as a backtrace.
    wavedb::app::panics::install_hook();
    let level = if cli.quiet {
        "error"
    } else {
        match cli.verbose {
            0 => "warn",
            1 => "info",
            _ => "debug",
        }
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("WAVEDB_LOG")
                .unwrap_or_else(|_| level.into()),
        )
        .with_writer(wavedb::engine::exec::LogWriter::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_target(false)
        .without_time()
        .init();
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| dispatch(cli))) {
        Ok(Ok(code)) => ExitCode::from(code),
        Ok(Err(e)) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code() as u8)
        }
        Err(p) => {
            eprintln!("{}", wavedb::app::panics::report(&*p));
            ExitCode::from(101)
        }
    }
}

/// Set once standard output has been closed by its reader (`wavedb plan … | head`): what
/// is left to print is dropped, and the command ends with its own exit code.
static STDOUT_CLOSED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Writes to standard output; a closed one is noted and the output dropped, any other
/// failure to write fails the command.
fn stdout_write(args: std::fmt::Arguments) -> Result<(), AppError> {
    use std::io::Write as _;
    use std::sync::atomic::Ordering;
    if STDOUT_CLOSED.load(Ordering::Relaxed) {
        return Ok(());
    }
    match std::io::stdout().write_fmt(args) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            STDOUT_CLOSED.store(true, Ordering::Relaxed);
            Ok(())
        }
        Err(e) => Err(AppError::Failed(format!(
            "cannot write to standard output: {e}"
        ))),
    }
}

/// `println!` that neither panics on a closed standard output nor ignores another failure.
macro_rules! outln {
    ($($t:tt)*) => {
        stdout_write(format_args!("{}\n", format_args!($($t)*)))?
    };
}

/// `print!`, likewise.
macro_rules! out {
    ($($t:tt)*) => {
        stdout_write(format_args!($($t)*))?
    };
}

fn dispatch(cli: Cli) -> Result<u8, AppError> {
    let quiet = cli.quiet;
    match cli.cmd {
        Cmd::Run {
            p,
            target,
            node,
            jobs,
            json,
            out,
            expect_recipe,
            expect_key,
            wait_inputs,
        } => {
            let c = common(&p);
            let progress = !quiet && std::io::stderr().is_terminal();
            let check = app::NodeCheck {
                expect_recipe,
                expect_key,
                wait_inputs: std::time::Duration::from_secs(wait_inputs),
            };
            let go = || {
                app::run(
                    &c,
                    &target,
                    node.as_deref(),
                    &check,
                    out.as_deref(),
                    progress,
                )
            };
            let report = match jobs {
                Some(0) => return Err(AppError::Usage("--jobs must be at least 1".into())),
                Some(n) => rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| AppError::Usage(format!("cannot start {n} threads: {e}")))?
                    .install(go)?,
                None => go()?,
            };
            if json {
                outln!("{}", serde_json::to_string_pretty(&report).expect("json"));
            } else if !quiet {
                eprintln!(
                    "{:<48} {:<7} {:>9} {:>11}",
                    "node", "status", "seconds", "bytes"
                );
                for n in &report.nodes {
                    let st = match n.status {
                        Status::Hit => "hit",
                        Status::Ran => "ran",
                        Status::Failed => "failed",
                    };
                    eprintln!("{:<48} {:<7} {:>9.3} {:>11}", n.id, st, n.seconds, n.bytes);
                }
                eprintln!(
                    "{} files of these nodes in the output directory",
                    report.outputs.len()
                );
                if !report.stale.is_empty() {
                    let n = report.stale.len();
                    eprintln!(
                        "note: the output directory also holds the files of {n} node{} this pipeline does not have ({}); `wavedb clean {}` removes them",
                        if n == 1 { "" } else { "s" },
                        app::first_few(&report.stale),
                        clean_args(&p, out.as_deref()),
                    );
                }
            }
            if report.failed() {
                for n in report.nodes.iter().filter(|n| n.status == Status::Failed) {
                    let e = n.error.as_deref().unwrap_or("");
                    if e.starts_with(n.id.as_str()) {
                        eprintln!("failed: {e}");
                    } else {
                        eprintln!("failed: {}: {e}", n.id);
                    }
                }
                return Ok(1);
            }
            Ok(0)
        }
        Cmd::Submit {
            p,
            scheduler: SchedulerName::Slurm,
            target,
            partition,
            sbatch_args,
            dry_run,
            log_dir,
            wavedb,
            json,
        } => {
            let opts = wavedb::submit::SubmitOptions {
                targets: target,
                partition,
                sbatch_args,
                dry_run,
                log_dir,
                wavedb,
            };
            let r = wavedb::submit::submit(&common(&p), &opts, &mut wavedb::submit::Slurm)?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&r).expect("json"));
            } else if dry_run {
                for t in &r.tasks {
                    let extra: Vec<String> = opts
                        .sbatch_args
                        .iter()
                        .map(|a| wavedb::submit::sh_quote(a))
                        .collect();
                    outln!(
                        "# sbatch --parsable {}{}\n{}",
                        if extra.is_empty() {
                            String::new()
                        } else {
                            format!("{} ", extra.join(" "))
                        },
                        wavedb::submit::script_path(&r.log_dir, &t.node).display(),
                        t.script
                    );
                }
                outln!(
                    "# dry run: {} jobs would be submitted, {} nodes are cached",
                    r.tasks.len(),
                    r.cached.len()
                );
            } else {
                outln!("{:<48} {:>10}  after", "node", "job");
                for t in &r.tasks {
                    outln!(
                        "{:<48} {:>10}  {}{}",
                        t.node,
                        t.job.as_deref().unwrap_or("-"),
                        t.after.join(", "),
                        if t.queued_before {
                            " (queued before)"
                        } else {
                            ""
                        }
                    );
                }
                let new = r.tasks.iter().filter(|t| !t.queued_before).count();
                outln!(
                    "{}: submitted {new} jobs ({} already queued), {} nodes cached; scripts and logs in {}",
                    r.pipeline,
                    r.tasks.len() - new,
                    r.cached.len(),
                    r.log_dir.display()
                );
                let ids: Vec<&str> = r.tasks.iter().filter_map(|t| t.job.as_deref()).collect();
                if !ids.is_empty() {
                    outln!("job ids: {}", ids.join(","));
                }
            }
            Ok(0)
        }
        Cmd::Plan {
            p,
            target,
            json,
            out,
        } => {
            let rows = app::plan(&common(&p), &target, out.as_deref())?;
            if json {
                outln!("{}", serde_json::to_string_pretty(&rows).expect("json"));
            } else {
                outln!("{:<48} {:<7} {:<7} reason", "node", "status", "files");
                for r in &rows {
                    let files = r.files.as_deref().unwrap_or("-");
                    let reason = match (r.reason.as_str(), r.files_reason.as_str()) {
                        (why, "") => why.to_string(),
                        ("", files) => format!("files: {files}"),
                        (why, files) => format!("{why}; files: {files}"),
                    };
                    outln!("{:<48} {:<7} {:<7} {reason}", r.id, r.status, files);
                }
            }
            Ok(0)
        }
        Cmd::Explain { p, node } => {
            out!("{}", app::explain(&common(&p), &node)?);
            Ok(0)
        }
        Cmd::Export {
            p,
            node,
            format,
            out,
        } => {
            let files = app::export(&common(&p), &node, &format, &out)?;
            if !quiet {
                let n = files.len();
                let files = if n == 1 { "file" } else { "files" };
                eprintln!("wrote {n} {files} under {}", out.display());
            }
            Ok(0)
        }
        Cmd::Edit {
            p,
            variant,
            port,
            bind,
            no_open,
            save_to,
        } => {
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let flag = stop.clone();
            ctrlc::set_handler(move || flag.store(true, std::sync::atomic::Ordering::SeqCst))
                .map_err(|e| AppError::Failed(format!("cannot watch for Ctrl-C: {e}")))?;
            let opts = wavedb::edit::EditOptions {
                variant,
                addr: std::net::SocketAddr::new(bind, port),
                save_to,
                progress: !quiet && std::io::stderr().is_terminal(),
            };
            wavedb::edit::command(&common(&p), &opts, &stop, &|url| {
                use std::io::Write;
                // The address goes to the terminal or to the script that started the editor;
                // a closed standard output leaves the server serving.
                let mut o = std::io::stdout();
                let _ = writeln!(o, "wavedb edit: {url}");
                let _ = o.flush();
                if !no_open {
                    wavedb::edit::open_browser(url);
                }
            })?;
            Ok(0)
        }
        Cmd::Clean {
            p,
            out,
            dry_run,
            json,
        } => {
            let r = app::clean(&common(&p), out.as_deref(), dry_run)?;
            let failed = r.removed.as_ref().is_some_and(|rm| !rm.errors.is_empty());
            if json {
                outln!("{}", serde_json::to_string_pretty(&r).expect("json"));
                return Ok(if failed { 1 } else { 0 });
            }
            for s in &r.stale {
                outln!("{:<48} {:>6} files", s.node, s.files.len());
            }
            let files: usize = r.stale.iter().map(|s| s.files.len()).sum();
            match &r.removed {
                None => outln!(
                    "dry run: {files} files of {} nodes this pipeline does not have would be removed from {}",
                    r.stale.len(),
                    r.out_dir
                ),
                Some(rm) => {
                    outln!(
                        "removed {} files ({} bytes) and {} empty directories of {} nodes this pipeline does not have from {}",
                        rm.files,
                        rm.bytes,
                        rm.dirs,
                        r.stale.len(),
                        r.out_dir
                    );
                    for e in &rm.errors {
                        eprintln!("error: {e}");
                    }
                }
            }
            Ok(if failed { 1 } else { 0 })
        }
        Cmd::Cache { cmd } => match cmd {
            CacheCmd::Stats { cache, json } => {
                let s = wavedb::cache::Store::open_existing(&cache.cache_dir)?.stats();
                if json {
                    outln!("{}", serde_json::to_string_pretty(&s).expect("json"));
                } else {
                    outln!(
                        "entries {}  blobs {}  raw {} B  stored {} B",
                        s.entries,
                        s.blobs,
                        s.raw_bytes,
                        s.stored_bytes
                    );
                    for (k, (n, raw, stored)) in &s.per_kind {
                        outln!("  {k:<10} {n:>6} entries  raw {raw:>12} B  stored {stored:>12} B");
                    }
                    if s.aux_files > 0 {
                        outln!(
                            "auxiliary files {}  stored {} B (warp registrations)",
                            s.aux_files,
                            s.aux_bytes
                        );
                    }
                }
                Ok(0)
            }
            CacheCmd::Verify { cache } => {
                let r = wavedb::cache::Store::open_existing(&cache.cache_dir)?.verify();
                outln!(
                    "checked {} blobs, {} entries{}",
                    r.blobs_checked,
                    r.entries_checked,
                    match r.aux_checked {
                        0 => String::new(),
                        n => format!(", {n} auxiliary files"),
                    }
                );
                for p in &r.problems {
                    outln!("damaged: {p}");
                }
                if let Some(q) = &r.quarantine {
                    outln!(
                        "moved what is damaged to {}: the next run recomputes it; \
                         `wavedb cache gc` removes the quarantine",
                        q.display()
                    );
                }
                Ok(if r.problems.is_empty() { 0 } else { 1 })
            }
            CacheCmd::Gc {
                cache,
                pipeline,
                sets,
                max_size,
            } => {
                let max = max_size
                    .as_deref()
                    .map(app::parse_size)
                    .transpose()
                    .map_err(AppError::Usage)?;
                let r = app::gc(&cache.cache_dir, &pipeline, &sets, max)?;
                outln!(
                    "removed {} entries, {} blobs and {} temporaries ({} bytes), and {} bytes of quarantine",
                    r.entries,
                    r.blobs,
                    r.temporaries,
                    r.bytes,
                    r.quarantined_bytes
                );
                if r.aux > 0 {
                    outln!(
                        "removed {} auxiliary files (warp registrations) unused for 7 days",
                        r.aux
                    );
                }
                Ok(0)
            }
        },
    }
}
