//! `rigmo`: vertex-cache → skinned mesh. See `rigmo --help`.

mod commands;

use clap::Parser;

fn main() {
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
