//! `hpctl dashboard --host H COMMAND`: one dashboard command, its reply on stdout.

use std::process::ExitCode;

use anyhow::Result;
use clap::Args;
use hp_rtde::client::DashboardClient;
use hp_rtde::dashboard::{DashboardCommand, DASHBOARD_PORT};
use serde_json::json;

/// Arguments of `hpctl dashboard`.
#[derive(Debug, Args)]
pub struct DashboardArgs {
    /// Controller host name or address.
    #[arg(long)]
    host: String,
    /// Dashboard port.
    #[arg(long, default_value_t = DASHBOARD_PORT)]
    port: u16,
    /// Seconds to wait for the connection and the reply.
    #[arg(long, default_value_t = 5.0)]
    timeout: f64,
    /// Print {"command","reply"} as JSON.
    #[arg(long)]
    json: bool,
    /// The command: "power on", power-off, "brake release", play, stop, pause, robotmode,
    /// safetystatus, safetymode, programState, "unlock protective stop", "close safety popup",
    /// "is in remote control", PolyscopeVersion, "get serial number".
    #[arg(required = true, num_args = 1..)]
    command: Vec<String>,
}

/// Runs `hpctl dashboard …`: 0 on success, 1 when the controller refused (e.g. "Failed to
/// execute: play"), 2 for bad input or no connection.
pub fn run(a: DashboardArgs) -> Result<ExitCode> {
    let command = DashboardCommand::from_user(&a.command.join(" "))?;
    let timeout = crate::rtde::seconds("--timeout", a.timeout)?;
    crate::rtde::runtime()?.block_on(async {
        let mut d = DashboardClient::connect(&a.host, a.port, timeout).await?;
        let reply = d.request(command).await?;
        let line = reply.to_line();
        if a.json {
            println!("{}", json!({"command": command.as_str(), "reply": line}));
        } else {
            println!("{line}");
        }
        if reply.is_failure() {
            eprintln!(
                "hpctl: {}:{} refused {:?}: {:?}",
                a.host,
                a.port,
                command.as_str(),
                line
            );
            return Ok(ExitCode::from(1));
        }
        Ok(ExitCode::SUCCESS)
    })
}
