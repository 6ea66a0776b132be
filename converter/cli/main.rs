//! `rigmo`: vertex-cache → skinned mesh. See `rigmo --help`.

mod batch;
mod commands;
mod destinations;
mod dit;
mod train;

use clap::Parser;

fn main() {
    // Die quietly on a closed pipe (`rigmo convert --deps | head`), as command-line tools
    // do, instead of panicking on the next print.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = commands::Cli::parse();
    let code = match commands::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("rigmo: error: {e}");
            e.exit_code()
        }
    };
    std::process::exit(code);
}
