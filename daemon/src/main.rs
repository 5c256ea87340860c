//! `formationd`: Formation's daemon and tools. See `formationd --help`.

use clap::Parser;
use formationd::cli::{Cli, run};
use std::process::ExitCode;

fn main() -> ExitCode {
    // Like other Unix tools, end quietly when stdout is a closed pipe (`formationd ... | head`)
    // instead of panicking in println!.
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    let cli = Cli::parse();
    formationd::rt::realtime::raise_fd_limit();
    formationd::logging::init(cli.verbose);
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("formationd: error: {e:#}");
            ExitCode::from(formationd::cli::EXIT_FAILURE)
        }
    }
}
