//! `enmbench`: simulation-in-the-loop test bench for 2D-LiDAR global
//! localization with an efficient neural map (ENM-MCL).

mod bench;
mod campaign;
mod cli;
mod cmd;
mod dataset;
mod evalmap;
mod events;
mod fuzz;
mod localizer;
mod logs;
mod maps;
mod metrics;
mod outputs;
mod peak;
mod progress;
mod replay;
mod report;
mod ros;
mod scenario;
mod scoring;
mod session;
mod soak;
mod summary;
mod tf;
mod track;

use clap::Parser;

fn main() {
    let cli = cmd::Cli::parse();
    outputs::install_interrupt_cleanup();
    let result = cmd::run(cli);
    if outputs::interrupted() {
        // The signal handler is removing temporary files and exits with 128 + signal.
        loop {
            std::thread::park();
        }
    }
    if let Err(err) = result {
        eprintln!("error: {}", error_chain(&err));
        std::process::exit(1);
    }
}

/// The error and its causes, joined by `: `, leaving out a cause whose text
/// the message before it already contains (error types that print their
/// cause and also keep it as the source would otherwise repeat it).
fn error_chain(err: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[test]
    fn a_cause_already_in_the_message_is_printed_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(logio::LogError::Open {
            path: "x.mcap".into(),
            source: io,
        })
        .context("reading the log");
        let text = error_chain(&e);
        assert_eq!(text.matches("no such file").count(), 1, "{text}");
        assert!(
            text.starts_with("reading the log: cannot open x.mcap"),
            "{text}"
        );
        // A cause that adds something new is kept.
        let e = anyhow::anyhow!("inner reason").context("outer step");
        assert_eq!(error_chain(&e), "outer step: inner reason");
    }
}
