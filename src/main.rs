//! The `starplate` binary.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    // `starplate … | head` should end quietly like any Unix tool, not panic on EPIPE: restore
    // the default SIGPIPE action that the Rust runtime replaces with "ignore".
    #[cfg(unix)]
    // SAFETY: called first thing in `main`, before any thread exists; SIG_DFL is a valid action.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let args = cli::Cli::parse();
    let result = match &args.command {
        cli::Command::Render(a) => cli::render::run(a),
        cli::Command::Centroid(a) => cli::centroid::run(a),
        cli::Command::Plate(a) => cli::plate::run(a),
        cli::Command::Campaign(a) => cli::campaign::run(a),
        cli::Command::Budget(a) => cli::budget::run(a),
        cli::Command::Paper(cli::paper::PaperCommand::Table2(a)) => cli::paper::run(a),
        cli::Command::Bench(cli::bench::BenchCommand::Render(a)) => cli::bench::run(a),
        cli::Command::Bench(cli::bench::BenchCommand::Centroid(a)) => cli::bench_centroid::run(a),
        cli::Command::Bench(cli::bench::BenchCommand::Sky(a)) => cli::bench_sky::run(a),
        cli::Command::Bench(cli::bench::BenchCommand::Atlas(a)) => cli::bench::run_atlas(a),
        cli::Command::Bench(cli::bench::BenchCommand::Batch(a)) => cli::batch::run_bench(a),
        cli::Command::Batch(a) => cli::batch::run(a),
        cli::Command::Optics(cli::optics::OpticsCommand::Report(a)) => cli::optics::run(a),
        cli::Command::Config(c) => cli::config::run(c),
        cli::Command::Validate(a) => cli::config::validate(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", message(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes in one line, each said once: a library error that names its file
/// and shows its cause (`Error::Io`: "path: No such file …") is not followed by that cause
/// again.
fn message(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.ends_with(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}
