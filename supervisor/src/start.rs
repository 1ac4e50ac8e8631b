//! The start order of a launch: a process starts once every process it names in `after:` is
//! ready; processes whose dependencies are met start together.

/// Which processes may start, given which are ready.
#[derive(Debug)]
pub struct StartOrder {
    /// Per process, the indices of the processes it waits for.
    after: Vec<Vec<usize>>,
    started: Vec<bool>,
}

/// What is wrong with a launch's `after:` lists: the process's index, and why.
#[derive(Debug, PartialEq)]
pub struct OrderError {
    pub process: usize,
    pub reason: String,
}

impl StartOrder {
    /// `processes`: each one's name and the names it waits for.
    pub fn new(processes: &[(&str, &[String])]) -> Result<Self, OrderError> {
        let index = |name: &str| processes.iter().position(|(n, _)| *n == name);
        let mut after = Vec::with_capacity(processes.len());
        for (i, (name, deps)) in processes.iter().enumerate() {
            let mut waits = Vec::new();
            for dep in deps.iter() {
                let Some(j) = index(dep) else {
                    return Err(OrderError {
                        process: i,
                        reason: format!(
                            "`{name}` waits for `{dep}`, which is not in the launch file"
                        ),
                    });
                };
                if j == i {
                    return Err(OrderError {
                        process: i,
                        reason: format!("`{name}` waits for itself"),
                    });
                }
                waits.push(j);
            }
            after.push(waits);
        }
        let order = Self {
            started: vec![false; after.len()],
            after,
        };
        order.check_acyclic(processes)?;
        Ok(order)
    }

    /// Every process can start in some order (Kahn's algorithm); else the first one on a cycle.
    fn check_acyclic(&self, processes: &[(&str, &[String])]) -> Result<(), OrderError> {
        let mut ready = vec![false; self.after.len()];
        loop {
            let next: Vec<usize> = (0..self.after.len())
                .filter(|&i| !ready[i] && self.after[i].iter().all(|&j| ready[j]))
                .collect();
            if next.is_empty() {
                break;
            }
            for i in next {
                ready[i] = true;
            }
        }
        match ready.iter().position(|r| !r) {
            None => Ok(()),
            Some(i) => Err(OrderError {
                process: i,
                reason: format!(
                    "`{}` can never start: its `after:` dependencies wait for each other in a circle",
                    processes[i].0
                ),
            }),
        }
    }

    /// The processes to start now (everything they wait for is `ready`), marked started.
    pub fn startable(&mut self, ready: &[bool]) -> Vec<usize> {
        let now: Vec<usize> = (0..self.after.len())
            .filter(|&i| !self.started[i] && self.after[i].iter().all(|&j| ready[j]))
            .collect();
        for &i in &now {
            self.started[i] = true;
        }
        now
    }

    /// Whether every process has been started.
    pub fn all_started(&self) -> bool {
        self.started.iter().all(|s| *s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn deps(d: &[&str]) -> Vec<String> {
        d.iter().map(|s| (*s).to_owned()).collect()
    }

    #[test]
    fn a_process_starts_once_everything_it_names_is_ready() {
        let (e, p, v, s) = (
            deps(&[]),
            deps(&["estimator"]),
            deps(&["estimator"]),
            deps(&["planner", "vmc"]),
        );
        let procs = [
            ("estimator", &e[..]),
            ("planner", &p[..]),
            ("vmc", &v[..]),
            ("sim", &s[..]),
        ];
        let mut order = StartOrder::new(&procs).unwrap();
        let mut ready = [false; 4];
        assert_eq!(order.startable(&ready), [0]);
        assert_eq!(order.startable(&ready), Vec::<usize>::new(), "started once");
        ready[0] = true;
        // The planner and the VMC wait for the estimator only: they start together.
        assert_eq!(order.startable(&ready), [1, 2]);
        ready[1] = true;
        assert!(
            order.startable(&ready).is_empty(),
            "the sim waits for the VMC too"
        );
        ready[2] = true;
        assert_eq!(order.startable(&ready), [3]);
        assert!(order.all_started());
    }

    #[test]
    fn a_circle_of_dependencies_is_refused() {
        let (a, b, c) = (deps(&["vmc"]), deps(&["estimator"]), deps(&[]));
        let procs = [("estimator", &a[..]), ("vmc", &b[..]), ("sim", &c[..])];
        let e = StartOrder::new(&procs).unwrap_err();
        assert_eq!(e.process, 0);
        assert!(e.reason.contains("circle"), "{}", e.reason);
    }

    #[test]
    fn an_unknown_dependency_is_refused() {
        let a = deps(&["simulator"]);
        let e = StartOrder::new(&[("vmc", &a[..])]).unwrap_err();
        assert!(e.reason.contains("`simulator`"), "{}", e.reason);
    }
}
