//! `resmon iceoryx2-config --domain D --robots N`: the iceoryx2 configuration (TOML) of a bridge
//! in one domain of a run, such as iceoryx2's zenoh link tunnel (which reads
//! `./config/iceoryx2.toml`): the domain's files, and defaults with which its mirror services
//! accept every resmon port (`ipc_types::iceoryx2_bridge_config`).

/// Command line of `resmon iceoryx2-config`.
#[derive(Debug, Clone, clap::Args)]
pub struct Iceoryx2ConfigArgs {
    /// The domain (a process's `--domain`, or the run prefix when processes give none).
    #[arg(long)]
    pub domain: String,
    /// Robots in the team (sizes the services).
    #[arg(long)]
    pub robots: u32,
}

/// The TOML text of the domain's iceoryx2 configuration.
pub fn run(args: &Iceoryx2ConfigArgs) -> Result<String, Box<dyn std::error::Error>> {
    bridge_config_toml(&args.domain, args.robots)
}

/// The bridge configuration of `domain` for `robots` robots, as the TOML iceoryx2 reads.
pub fn bridge_config_toml(domain: &str, robots: u32) -> Result<String, Box<dyn std::error::Error>> {
    let config = ipc_types::iceoryx2_bridge_config(domain, robots)?;
    Ok(toml::to_string(&config)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_toml_reads_back_as_the_bridge_config() {
        let args = Iceoryx2ConfigArgs { domain: "hostA".into(), robots: 9 };
        let text = run(&args).expect("config");
        assert!(text.contains("rsm.hostA."), "{text}");
        let parsed: iceoryx2::config::Config = toml::from_str(&text).expect("valid TOML config");
        assert_eq!(parsed, ipc_types::iceoryx2_bridge_config("hostA", 9).expect("config"));
    }

    #[test]
    fn a_bad_domain_or_team_is_a_clear_error() {
        let err = run(&Iceoryx2ConfigArgs { domain: "a/b".into(), robots: 9 }).unwrap_err().to_string();
        assert!(err.contains("'/'"), "{err}");
        let err = run(&Iceoryx2ConfigArgs { domain: "a".into(), robots: 0 }).unwrap_err().to_string();
        assert!(err.contains("robot_count = 0"), "{err}");
    }
}
