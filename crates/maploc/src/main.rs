//! `maploc`: localize an RGB-D camera + IMU rig inside a known point-cloud map.
//!
//! The binary is the CLI plus glue: each subcommand lives in its own module under `cmd/`
//! and wires the library crates together.

use clap::{Parser, Subcommand};

mod cmd;
mod config;
mod map_store;

#[derive(Parser, Debug)]
#[command(
    name = "maploc",
    version,
    about = "Localize an RGB-D + IMU rig in a known point-cloud map"
)]
struct Cli {
    /// More log output (-v info, -vv debug, -vvv trace); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Trajectory error (ATE, RPE) of an estimate against ground truth, TUM files; as evo.
    Eval(cmd::eval::EvalArgs),
    /// A public RGB-D dataset (7-Scenes, 3DMatch split, TUM RGB-D, Redwood) as a sequence, with
    /// an IMU synthesized from its poses.
    Import(cmd::import::ImportArgs),
    /// Prior-map tools.
    #[command(subcommand)]
    Map(cmd::map::MapCommand),
    /// Synthetic sequence with ground truth: a room or corridor, a flight, Xtion + Phidget noise.
    Simulate(cmd::simulate::SimulateArgs),
    /// Re-run the orientation filter (our Madgwick) over a recorded IMU file.
    Ahrs(cmd::ahrs::AhrsArgs),
    /// IMU calibration from a rest recording (and the six-position test) -> a TOML file.
    Calibrate(cmd::calibrate::CalibrateArgs),
    /// Process a recorded sequence against a map (the thesis' processor).
    Replay(cmd::replay::ReplayArgs),
    /// The live localizer: sources -> localizer -> the pose to the flight controller over UDP
    /// MAVLink 2.
    Run(cmd::run::RunArgs),
    /// Capture a sequence in the thesis layout (devices, simulator or a recording), crash-safe.
    Record(cmd::record::RecordArgs),
    /// Simulate a room and a figure-eight flight, localize it in both modes, evaluate.
    Demo(cmd::demo::DemoArgs),
    /// Per-stage timings on a simulated frame and map, to size a companion computer.
    Bench(cmd::bench::BenchArgs),
    /// What is plugged in (Xtion, PhidgetSpatial), and whether this user may open it.
    Devices(cmd::devices::DevicesArgs),
    /// Register one cloud to another with ICP (PCL point-to-point or point-to-plane) and print
    /// the transform and diagnostics.
    Register(cmd::register::RegisterArgs),
}

fn main() -> std::process::ExitCode {
    // The host monotonic clock counts from its first reading: make that the process start.
    maploc_devices::clock::host_now();
    let cli = Cli::parse();
    // The daemon's (and the recorder's) stdout is the journal: it must not die with a reader
    // that went away.
    if !matches!(cli.command, Command::Run(_) | Command::Record(_)) {
        die_quietly_on_closed_stdout();
    }
    init_logging(cli.verbose);
    let result = match cli.command {
        Command::Eval(a) => cmd::eval::run(a),
        Command::Import(a) => cmd::import::run(a),
        Command::Map(c) => cmd::map::run(c),
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Ahrs(a) => cmd::ahrs::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Run(a) => cmd::run::run(a),
        Command::Record(a) => cmd::record::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Devices(a) => cmd::devices::run(a),
        Command::Register(a) => cmd::register::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// `maploc eval ... | head` must end as `ls | head` does, silently. Rust ignores SIGPIPE, so a
/// write to a closed pipe is an error and `println!` panics on it; with the default action the
/// process ends by the signal (status 141 in a shell) at the first such write. Every subcommand
/// today is a batch job whose output is worthless once its reader is gone. (A long-running daemon
/// would keep ignoring it: its stdout is the journal, and UDP sends never raise SIGPIPE.)
fn die_quietly_on_closed_stdout() {
    // SAFETY: called first in main, before any thread exists; SIG_DFL is a valid disposition.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn init_logging(verbose: u8) {
    let default = match verbose {
        0 => "warn",
        1 => "info",
        2 => "debug",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        // Colour codes only for a terminal: the journal and log files get plain text.
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .init();
}
