//! Prints one line per decision of a fixed set (the paper scenario's decisions and seeded
//! generated teams under every optimising policy), with the added edges and J's bits, so that a
//! change to the planner can be checked for the same decisions: run it before and after and diff.
//! `--nodes` appends the search nodes of each decision (they may differ where decisions do not).
//!
//! `cargo run --release -p planner --example decision_dump [-- --nodes] > decisions.txt`

use planner::instances::{generated_instance, paper_fault_instances};
use planner::{plan, solve_misdp, PlanOutcome, PlanRequest, Policy};

fn line(name: &str, policy: &str, out: &PlanOutcome, nodes: bool) -> String {
    let j = out.objective.map(f64::to_bits);
    let tail = if nodes { format!(" nodes={}", out.nodes) } else { String::new() };
    format!("{name} {policy}: {:?} {:?} {:?}{tail}", out.added, j, out.status)
}

fn main() {
    let nodes = std::env::args().any(|a| a == "--nodes");
    let (model, decisions) = paper_fault_instances().expect("the paper scenario loads");
    for d in &decisions {
        for policy in [Policy::Exact, Policy::Paper { epsilon: None }, Policy::Misdp { budget: 2 }] {
            let out = plan(&PlanRequest::new(&model, &d.resources, &d.graph_before), &policy).expect("valid request");
            println!("{}", line(&format!("paper failure {}", d.failure), &format!("{policy:?}"), &out, nodes));
        }
    }
    for robots in [9, 16, 32, 50, 64, 100, 150] {
        for losing in 1..=4 {
            for seed in 1..=4 {
                let Ok(inst) = generated_instance(robots, losing, seed) else { continue };
                let mut policies = vec![Policy::Exact, Policy::Paper { epsilon: None }, Policy::Misdp { budget: 1 }, Policy::Misdp { budget: 2 }];
                if robots <= 64 {
                    policies.push(Policy::Misdp { budget: 3 });
                }
                let req = PlanRequest::new(&inst.model, &inst.resources, &inst.graph);
                for policy in policies {
                    println!("{}", line(&inst.name, &format!("{policy:?}"), &plan(&req, &policy).expect("valid request"), nodes));
                }
                let weighted = PlanRequest { positions: Some(&inst.positions), distance_weight: 0.5, ..req };
                println!("{}", line(&inst.name, "Exact, distance weight 0.5", &plan(&weighted, &Policy::Exact).expect("valid request"), nodes));
            }
        }
    }
    for (robots, budget) in [(9, 3), (32, 3), (50, 2), (50, 3)] {
        for seed in 1..=3 {
            let inst = generated_instance(robots, 1, seed).expect("instance");
            let out = solve_misdp(&inst.model, &inst.resources, &inst.graph, budget);
            let added = out.graph.map(|g| inst.graph.difference(&g).0);
            let tail = if nodes { format!(" nodes={}", out.nodes) } else { String::new() };
            println!("{} solve_misdp e={budget}: {added:?} {:?}{tail}", inst.name, out.objective.map(f64::to_bits));
        }
    }
}
