//! `boatland`: the daemon and its command-line interface. The daemon arrives with the daemon
//! issue; for now the binary checks a controller config file.

use anyhow::Context;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "boatland", version, about = "Lands a multirotor on a moving boat over MAVLink")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Validate a controller config file (TOML) and print it with every default filled in.
    CheckConfig {
        /// The file to check.
        file: std::path::PathBuf,
    },
    /// Print the embedded default controller config.
    DefaultConfig,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::CheckConfig { file } => {
            let cfg = boatland::config::ControllerConfig::load(&file)?;
            print!("{}", toml::to_string_pretty(&cfg).context("serialising the config")?);
        }
        Command::DefaultConfig => {
            print!("{}", toml::to_string_pretty(&boatland::config::ControllerConfig::default())?);
        }
    }
    Ok(())
}
