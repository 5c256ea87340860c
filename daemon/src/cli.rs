//! Command-line interface of `formationd`.

use crate::check_config;
use anyhow::Result;
use clap::{Parser, Subcommand};
use formation_config::{ChannelLayout, Config, ConfigError, LoopSync};
use formation_control::params::AutomatonKind;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Exit code for bad input (configuration, map, arguments).
pub const EXIT_BAD_INPUT: u8 = 2;
/// Exit code for other failures.
pub const EXIT_FAILURE: u8 = 1;

/// Formation: real-time formation control for teams of differential-drive rovers.
#[derive(Debug, Parser)]
#[command(name = "formationd", version, about)]
pub struct Cli {
    /// More log output (-v debug, -vv trace); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Sub-commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Validate a configuration (default: the embedded demo) and print a summary.
    CheckConfig {
        /// Configuration file; omit for the embedded default.
        file: Option<PathBuf>,
    },
    /// Run a scenario on the simulated backend in lock-step time (or at the wall clock's pace
    /// with --realtime, for the live view); write metrics.json, trace.csv, plot.svg and
    /// run.mcap.
    ///
    /// Exit code: 1 if a robot's body touched an obstacle, the bounds or another robot (the
    /// files are written all the same), 2 for bad input, 0 otherwise.
    Simulate {
        /// Scenario (configuration) file; omit for the embedded demo.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Automaton: `sliding` (the paper's) or `naive` (the chattering baseline).
        #[arg(long, value_parser = parse_automaton_arg)]
        automaton: Option<AutomatonKind>,
        /// Seed of the simulator's noise and drops.
        #[arg(long)]
        seed: Option<u64>,
        /// Output directory.
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Keep to the wall clock (one period per period) instead of running as fast as the
        /// CPU allows; with `[observe] foxglove` the live view serves the run. Ctrl-C ends the
        /// run early and still writes its files.
        #[arg(long)]
        realtime: bool,
        /// Serve the live view (the Foxglove WebSocket protocol) of a --realtime run on this
        /// address, e.g. 127.0.0.1:8765 (overrides `[observe] foxglove`).
        #[arg(long, value_name = "ADDR", requires = "realtime")]
        foxglove: Option<std::net::SocketAddr>,
    },
    /// Run many random scenarios on every core; write sweep.json and print how safe they were.
    ///
    /// The scenarios come from a documented generator, or are random maps around the fleet of
    /// --base; each runs in lock-step time on the simulated backend. The table: goals reached,
    /// BLOCKED runs and their reasons, contacts by kind, minimum clearances, Zeno bursts and
    /// the safety filter's work.
    ///
    /// Exit code: 1 if any run had a contact (robot-obstacle, robot-bounds or robot-robot) or a
    /// scenario could not run (a generator bug); 2 for bad input (--base); 0 otherwise. Zeno
    /// bursts and unreached goals are reported but do not change the exit code.
    ///
    /// The generator's distribution is documented in the source (daemon/src/sweep/generator.rs)
    /// and in the rustdoc of `formationd::sweep::generator`. Per-run log messages only with -v.
    Sweep {
        /// Scenarios to run.
        #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
        count: u64,
        /// Sweep seed: scenario I of seed S is always the same (`sweep-S-I`).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Keep this configuration's fleet (robots, starts, bodies, control, gains, map bounds)
        /// and draw random obstacles and goals around it.
        #[arg(long)]
        base: Option<PathBuf>,
        /// Output directory: sweep.json, failures/ and blocked/ (whose earlier sweep-*.toml are removed).
        #[arg(long, default_value = "sweep-out")]
        out: PathBuf,
        /// Worker threads (default: every available core).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..1025))]
        jobs: Option<u64>,
        /// Follower laws of generated fleets: `lpsi` only, or `mixed` with some l-l (not used
        /// with --base).
        #[arg(long, value_enum, default_value_t = crate::sweep::generator::FollowerLaws::Mixed)]
        followers: crate::sweep::generator::FollowerLaws,
        /// Measurement noise, delay and drops: `off`, `on` (every scenario) or `mixed` (40 %).
        #[arg(long, value_enum, default_value_t = crate::sweep::generator::NoiseMode::Mixed)]
        noise: crate::sweep::generator::NoiseMode,
        /// Save the TOML of every run with a contact, a Zeno burst or a goal neither reached
        /// nor BLOCKED in OUT/failures/, and of every other BLOCKED run in OUT/blocked/ (re-run
        /// one with `formationd simulate --scenario`).
        #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
        save_failures: bool,
    },
    /// Run the real-time control loop with the HAL bridge (the simulated backend). Without
    /// --config: the embedded demo, which ends by itself once the mission is done.
    Run {
        /// Configuration file (the daemon runs until SIGTERM/SIGINT).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Control loop only: the HAL runs in other processes (`formationd hal`).
        #[arg(long)]
        no_hal: bool,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Do not serve MAVLink goals.
        #[arg(long)]
        no_goal_server: bool,
        /// Record every set-point the HAL sends and every (v, omega) the robots report to this
        /// CSV file, for `formationd identify`.
        #[arg(long)]
        record_response: Option<PathBuf>,
        /// Record every tick (poses, commands, modes, formation errors, the safety filter) and
        /// the scene to this MCAP file, for Foxglove or any MCAP reader. A writer thread
        /// encodes the records; one that falls behind loses records (counted), never a tick.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// Serve the live view (the Foxglove WebSocket protocol; open ws://ADDR in Foxglove)
        /// on this address, e.g. 127.0.0.1:8765 (overrides `[observe] foxglove`).
        #[arg(long, value_name = "ADDR")]
        foxglove: Option<std::net::SocketAddr>,
    },
    /// Fit each robot's vehicle model to a set-point / response log (`run --record-response`)
    /// and print it as the robot's `[robots.vehicle]` table.
    Identify {
        /// The log (CSV: time_s,robot,kind,v_mps,w_radps).
        #[arg(long)]
        log: PathBuf,
        /// Only this robot.
        #[arg(long)]
        robot: Option<String>,
    },
    /// Plan a path on a map file with the Voronoi roadmap and A*; print it as JSON.
    Plan {
        /// Map file (`[bounds]` and `[[obstacles]]`).
        #[arg(long)]
        map: PathBuf,
        /// Start, as X,Y in metres.
        #[arg(long, value_parser = crate::plan_cmd::parse_point, allow_hyphen_values = true)]
        from: formation_control::vec2::Vec2,
        /// Goal, as X,Y in metres.
        #[arg(long, value_parser = crate::plan_cmd::parse_point, allow_hyphen_values = true)]
        to: formation_control::vec2::Vec2,
        /// Clearance the path keeps from obstacles and the bounds, m.
        #[arg(long, default_value_t = 0.5)]
        clearance: f64,
        /// Draw the map, the roadmap and the path into this SVG file.
        #[arg(long)]
        svg: Option<PathBuf>,
    },
    /// Measure the loop's timing: control loop and simulated HAL in separate processes.
    Jitter {
        /// Control rate, Hz.
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        /// Robots in the synthetic fleet.
        #[arg(long, default_value_t = 4)]
        robots: usize,
        /// Seconds to measure.
        #[arg(long, default_value_t = 5.0)]
        duration: f64,
        /// Channel layout: `per-robot` (a state and a command service per robot) or `fleet`
        /// (one of each for the whole fleet).
        #[arg(long, default_value = "per-robot", value_parser = parse_layout)]
        layout: ChannelLayout,
        /// `clock` (compute at each deadline) or `state` (wait for every robot's new state).
        #[arg(long, default_value = "clock", value_parser = parse_sync)]
        sync: LoopSync,
        /// Pin the control loop to this CPU (warns and goes on if not allowed).
        #[arg(long)]
        cpu: Option<usize>,
        /// Pin the HAL process to this CPU (another than the loop's, for a clean measurement).
        #[arg(long)]
        hal_cpu: Option<usize>,
        /// Run the loop (memory locked) and the HAL at this SCHED_FIFO priority (1 to 99).
        #[arg(long, value_parser = clap::value_parser!(u8).range(1..=99))]
        fifo: Option<u8>,
        /// Spin this long (s) before each deadline instead of sleeping (at most the period).
        #[arg(long, default_value_t = 0.0)]
        spin: f64,
        /// Hold a CPU latency request of this many microseconds while measuring (0: idle CPUs
        /// poll instead of halting; cyclictest holds 0 by default). Needs root.
        #[arg(long, value_parser = clap::value_parser!(u32).range(0..=i64::from(formation_config::MAX_CPU_DMA_LATENCY_US)))]
        cpu_dma_latency: Option<u32>,
        /// Write the report here as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write a wake-up latency histogram here as SVG.
        #[arg(long)]
        svg: Option<PathBuf>,
        /// Record every tick to this MCAP file while measuring (as `run --record`); the report
        /// then says what it holds, what it lost and its size.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
    },
    /// A simulated ArduPilot Rover speaking MAVLink (HEARTBEAT, modes, arming, EKF status,
    /// message intervals, GUIDED velocity set-points), moved by the simulator's physics.
    SimRover {
        /// Where to listen, e.g. udpin:127.0.0.1:14551.
        #[arg(long)]
        url: String,
        /// Its MAVLink system id.
        #[arg(long)]
        sysid: u8,
        /// Start pose and body of this robot of --config (default: origin, default body).
        #[arg(long)]
        robot: Option<String>,
        /// Configuration with the robot.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Seconds after boot until the EKF reports ready.
        #[arg(long, default_value_t = 2.0)]
        ekf_delay: f64,
        /// Where it boots: LAT,LON in degrees and the heading in radians (from east,
        /// counter-clockwise, as `start`; default 0). Its EKF origin is there too unless
        /// --ekf-origin says otherwise. Default: the --robot's start placed by `[map] origin`,
        /// else ArduPilot SITL's home.
        #[arg(long, value_parser = parse_geo_heading, allow_hyphen_values = true)]
        home: Option<(formation_config::GeoPoint, f64)>,
        /// Its EKF origin, LAT,LON[,ALT] (degrees, degrees, m): LOCAL_POSITION_NED is measured
        /// from here, as on a vehicle whose origin was set before it moved to its home.
        #[arg(long, value_parser = parse_geo, allow_hyphen_values = true)]
        ekf_origin: Option<formation_config::GeoPoint>,
        /// At exit (SIGTERM), write how the set-points arrived (count, most in one second,
        /// longest gap while moving) here as JSON: to check a link's set-point rate.
        #[arg(long)]
        stats_json: Option<PathBuf>,
        /// How it steers: `skid` (SERVO1/3_FUNCTION = 73/74, turns in place) or `car`
        /// (ground steering, turns no tighter than 1 m).
        #[arg(long, value_enum, default_value_t = SteeringArg::Skid)]
        steering: SteeringArg,
        /// Its ATC_STR_RAT_MAX, the steering controller's turn-rate limit, deg/s (0: none).
        #[arg(long, default_value_t = 120.0)]
        atc_str_rat_max: f64,
        /// Its WP_SPEED, the cap of GUIDED velocity set-points, m/s.
        #[arg(long, default_value_t = 2.0)]
        wp_speed: f64,
    },
    /// Benchmark the MAVLink backend: N simulated rovers, each on its own UDP link.
    MavlinkBench {
        /// Rovers.
        #[arg(long, default_value_t = 16)]
        rovers: usize,
        /// Telemetry rate per message type, Hz.
        #[arg(long, default_value_t = 50.0)]
        rate: f64,
        /// Rate of the polling loop, Hz.
        #[arg(long, default_value_t = 100.0)]
        loop_rate: f64,
        /// Seconds to measure.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
    },
    /// Bare iceoryx2 ping between two processes: the reference for state-to-command latency.
    Ping {
        /// Round trips to measure.
        #[arg(long, default_value_t = 10000)]
        samples: usize,
        /// Wait the 200 us between pings spinning instead of sleeping (the sender stays hot, as
        /// the loop does with `jitter --spin`).
        #[arg(long)]
        spin: bool,
    },
    /// The echo side of `ping` (started by it).
    #[command(hide = true)]
    PingEcho {
        /// Service tag.
        #[arg(long)]
        tag: String,
        /// Seconds to run.
        #[arg(long)]
        seconds: f64,
    },
    /// Run a HAL bridge only (the simulated backend) for some or all robots.
    Hal {
        /// Configuration file; omit for the embedded default.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Serve only this robot (repeatable); default: every robot.
        #[arg(long = "robot")]
        robots: Vec<String>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Measure the state-to-command round trip (spins after each step until the commands
        /// come) and write its percentiles here as JSON at exit (for timing runs).
        #[arg(long)]
        round_trip_json: Option<PathBuf>,
        /// Record every set-point sent and every (v, omega) reported to this CSV file, for
        /// `formationd identify`.
        #[arg(long)]
        record_response: Option<PathBuf>,
        /// Append to the recording instead of replacing it (a restarted HAL process).
        #[arg(long, hide = true, requires = "record_response")]
        record_append: bool,
    },
}

/// How `formationd sim-rover` steers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SteeringArg {
    /// Skid steering: turns in place.
    Skid,
    /// Car-like: ground steering.
    Car,
}

/// `LAT,LON[,ALT]` in degrees, degrees and metres.
fn parse_geo(s: &str) -> Result<formation_config::GeoPoint, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|_| format!("`{p}` is not a number")))
        .collect::<Result<_, _>>()?;
    let (lat, lon, alt) = match v[..] {
        [lat, lon] => (lat, lon, 0.0),
        [lat, lon, alt] => (lat, lon, alt),
        _ => return Err(format!("expected LAT,LON[,ALT], got `{s}`")),
    };
    if !(lat.is_finite() && lon.is_finite() && alt.is_finite()) || lat.abs() > 89.0 || lon.abs() > 180.0 {
        return Err(format!("`{s}`: latitude must be within 89 degrees of the equator, longitude within 180"));
    }
    Ok(formation_config::GeoPoint { lat, lon, alt })
}

/// `LAT,LON[,HEADING]`: degrees, degrees, radians (from east, counter-clockwise).
fn parse_geo_heading(s: &str) -> Result<(formation_config::GeoPoint, f64), String> {
    let parts: Vec<&str> = s.split(',').collect();
    let (geo, heading) = match parts[..] {
        [lat, lon] => (format!("{lat},{lon}"), 0.0),
        [lat, lon, h] => {
            let h: f64 = h.trim().parse().map_err(|_| format!("heading `{h}` is not a number"))?;
            if !h.is_finite() {
                return Err("the heading must be finite".into());
            }
            (format!("{lat},{lon}"), formation_control::angle::wrap(h))
        }
        _ => return Err(format!("expected LAT,LON[,HEADING], got `{s}`")),
    };
    Ok((parse_geo(&geo)?, heading))
}

fn parse_sync(s: &str) -> Result<LoopSync, String> {
    formation_config::parse_loop_sync(s).ok_or_else(|| format!("expected `clock` or `state`, got `{s}`"))
}

fn parse_layout(s: &str) -> Result<ChannelLayout, String> {
    formation_config::parse_channel_layout(s).ok_or_else(|| format!("expected `per-robot` or `fleet`, got `{s}`"))
}

fn parse_automaton_arg(s: &str) -> Result<AutomatonKind, String> {
    formation_config::parse_automaton(s).ok_or_else(|| format!("unknown automaton `{s}`: use `sliding` or `naive`"))
}

/// Loads `file`, or the embedded default when `None`.
pub fn load_config(file: Option<&Path>) -> Result<Config, ConfigError> {
    match file {
        Some(f) => formation_config::load_file(f),
        None => formation_config::embedded_default(),
    }
}

/// Runs one command and returns the process exit code.
pub fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::CheckConfig { file } => match load_config(file.as_deref()) {
            Ok(cfg) => {
                // Every check `run` makes before it drives.
                if let Err(e) = crate::preflight::check(&cfg) {
                    return not_startable(&e);
                }
                println!("{}", check_config::summary(&cfg));
                for w in check_config::warnings(&cfg) {
                    println!("warning: {w}");
                }
                Ok(ExitCode::SUCCESS)
            }
            Err(e) => bad_config(&e),
        },
        Command::Simulate { scenario, automaton, seed, out, realtime, foxglove } => {
            let cfg = match load_config(scenario.as_deref()) {
                Ok(c) => c,
                Err(e) => return bad_config(&e),
            };
            let live = crate::simulate_cmd::Live { realtime, foxglove: foxglove.or(cfg.observe.foxglove) };
            crate::simulate_cmd::run(&cfg, automaton, seed, &out, live)
        }
        Command::Sweep { count, seed, base, out, jobs, followers, noise, save_failures } => {
            let jobs = match jobs {
                Some(j) => j as usize,
                None => std::thread::available_parallelism().map_or(1, |n| n.get()),
            };
            let options =
                crate::sweep::report::SweepOptions { count, seed, base, jobs, followers, noise, save_failures };
            crate::sweep::cmd::run(&options, &out)
        }
        Command::Run { config, no_hal, duration, no_goal_server, record_response, record, foxglove } => {
            let cfg = match load_config(config.as_deref()) {
                Ok(c) => c,
                Err(e) => return bad_config(&e),
            };
            if let Err(e) = crate::preflight::check(&cfg) {
                return not_startable(&e);
            }
            let demo = config.is_none();
            let args = crate::run_cmd::RunArgs {
                no_hal,
                config_path: config.clone(),
                exit_after_arrival: demo.then_some(3.0),
                duration,
                goal_server: !no_goal_server,
                record_response,
                record,
                foxglove,
            };
            let outcome = crate::run_cmd::run(&cfg, args)?;
            println!("{}", outcome.summary);
            Ok(ExitCode::SUCCESS)
        }
        Command::Identify { log, robot } => {
            crate::identify_cmd::run(&log, robot.as_deref())?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Plan { map, from, to, clearance, svg } => {
            crate::plan_cmd::run(&map, from, to, clearance, svg.as_deref())
        }
        Command::Jitter {
            rate,
            robots,
            duration,
            layout,
            sync,
            cpu,
            hal_cpu,
            fifo,
            spin,
            cpu_dma_latency,
            json,
            svg,
            record,
        } => {
            let args = crate::jitter_cmd::JitterArgs {
                rate_hz: rate,
                robots,
                duration,
                layout,
                sync,
                loop_cpu: cpu,
                hal_cpu,
                fifo,
                spin,
                cpu_dma_latency_us: cpu_dma_latency,
                record,
            };
            let report = crate::jitter_cmd::jitter(args, json.as_deref(), svg.as_deref())?;
            println!("{}", serde_json::to_string_pretty(&report)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::SimRover {
            url,
            sysid,
            robot,
            config,
            ekf_delay,
            home,
            ekf_origin,
            stats_json,
            steering,
            atc_str_rat_max,
            wp_speed,
        } => {
            use formation_sim::mavlink_rover::{SimRoverOptions, sim_rover_for_robot};
            if let Err(m) = formation_config::check_mavlink_url(&url) {
                eprintln!("formationd: --url: {m}");
                return Ok(ExitCode::from(EXIT_BAD_INPUT));
            }
            let mut opts = match robot {
                Some(id) => {
                    let cfg = match load_config(config.as_deref()) {
                        Ok(c) => c,
                        Err(e) => return bad_config(&e),
                    };
                    let Some(i) = cfg.robot_index(&id) else {
                        eprintln!("formationd: no robot `{id}` in {}", cfg.source);
                        return Ok(ExitCode::from(EXIT_BAD_INPUT));
                    };
                    match sim_rover_for_robot(&cfg, i, url.clone()) {
                        Some(o) => o,
                        None if home.is_some() => {
                            SimRoverOptions::new(url, sysid, Default::default(), cfg.robots[i].params.robot)
                        }
                        None => {
                            eprintln!("formationd: robot `{id}` has no `start`: give --home LAT,LON[,HEADING]");
                            return Ok(ExitCode::from(EXIT_BAD_INPUT));
                        }
                    }
                }
                None => SimRoverOptions::new(url, sysid, Default::default(), Default::default()),
            };
            opts.system_id = sysid;
            if let Some((at, heading)) = home {
                opts = opts.at_home(at, heading);
            }
            if let Some(origin) = ekf_origin {
                // The same home, measured from another origin.
                let at = opts.home();
                let (north, east) = formation_hal::geo::ardupilot_distance_ne(origin, at);
                opts.ekf_origin = origin;
                opts.start = formation_control::kinematics::Pose::new(east, north, opts.start.theta);
            }
            opts.ekf_ready_after_s = ekf_delay;
            opts.stats_json = stats_json;
            opts.steering = match steering {
                SteeringArg::Skid => formation_sim::mavlink_rover::Steering::Skid,
                SteeringArg::Car => formation_sim::mavlink_rover::Steering::Car { min_turn_radius: 1.0 },
            };
            opts.steer_rate_max_deg = atc_str_rat_max;
            opts.wp_speed = wp_speed;
            let stop = crate::run_cmd::termination_flag()?;
            tracing::info!(url = opts.url.as_str(), sysid, "simulated ArduPilot Rover running; Ctrl-C stops");
            formation_sim::mavlink_rover::run_sim_rover(&opts, &stop)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::MavlinkBench { rovers, rate, loop_rate, duration } => {
            let r = crate::mavbench_cmd::run(rovers, rate, loop_rate, duration)?;
            println!("{}", serde_json::to_string_pretty(&r)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::Ping { samples, spin } => {
            let p = crate::ping_cmd::ping(samples, spin)?;
            println!("{}", serde_json::to_string_pretty(&p)?);
            Ok(ExitCode::SUCCESS)
        }
        Command::PingEcho { tag, seconds } => {
            crate::ping_cmd::echo(&tag, seconds)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Hal { config, robots, duration, round_trip_json, record_response, record_append } => {
            let cfg = match load_config(config.as_deref()) {
                Ok(c) => c,
                Err(e) => return bad_config(&e),
            };
            let record = record_response.as_deref().map(|p| (p, record_append));
            crate::run_cmd::hal(&cfg, &robots, duration, round_trip_json.as_deref(), record)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// A valid configuration that `run` cannot start with: exit 2, as for a bad one.
fn not_startable(e: &crate::preflight::PreflightError) -> Result<ExitCode> {
    eprintln!("formationd: configuration cannot run: {e}");
    Ok(ExitCode::from(EXIT_BAD_INPUT))
}

fn bad_config(e: &ConfigError) -> Result<ExitCode> {
    eprintln!("formationd: invalid configuration: {e}");
    Ok(ExitCode::from(EXIT_BAD_INPUT))
}
