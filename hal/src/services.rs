//! Channel names: one place for every process.

/// `formation/<fleet>/robot/<id>/state`: published by the HAL side.
pub fn state(fleet: &str, robot: &str) -> String {
    format!("formation/{fleet}/robot/{robot}/state")
}

/// `formation/<fleet>/robot/<id>/command`: published by the control loop.
pub fn command(fleet: &str, robot: &str) -> String {
    format!("formation/{fleet}/robot/{robot}/command")
}

/// `formation/<fleet>/states`: every robot's state in one sample (fleet layout), HAL side.
pub fn fleet_states(fleet: &str) -> String {
    format!("formation/{fleet}/states")
}

/// `formation/<fleet>/commands`: every robot's command in one sample (fleet layout), control side.
pub fn fleet_commands(fleet: &str) -> String {
    format!("formation/{fleet}/commands")
}

/// `formation/<fleet>/status`: published by the control loop for observers.
pub fn status(fleet: &str) -> String {
    format!("formation/{fleet}/status")
}

#[cfg(test)]
mod tests {
    #[test]
    fn names() {
        assert_eq!(super::state("demo", "leader"), "formation/demo/robot/leader/state");
        assert_eq!(super::command("demo", "f1"), "formation/demo/robot/f1/command");
        assert_eq!(super::status("demo"), "formation/demo/status");
        assert_eq!(super::fleet_states("demo"), "formation/demo/states");
        assert_eq!(super::fleet_commands("demo"), "formation/demo/commands");
    }
}
