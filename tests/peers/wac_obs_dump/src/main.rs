//! `wac-obs-dump CHECKPOINT OBS.csv`: OBS.csv holds one 16-value sensor observation per row
//! (docs/model.md §5 order; a header row is skipped), row k the observation the policy acts on
//! at step k+1 (row 0: the reset observation). The policy is reset once, then fed every row in
//! order. Output (CSV on standard output): step, the network input of the checkpoint's
//! observation layout, the normalised action a and the volts, as `wac eval` computes them.

use std::path::Path;

use wac::policy::ActorPolicy;
use wac::run_folder::checkpoint::load_actor;
use wac::task::{ActionMapper, Obs};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: wac-obs-dump CHECKPOINT OBS.csv");
        std::process::exit(2);
    }
    let (actor, config, _) = load_actor(Path::new(&args[1])).unwrap_or_else(|e| {
        eprintln!("wac-obs-dump: {e}");
        std::process::exit(1)
    });
    let mut policy = ActorPolicy::new(&actor, &config, "actor").unwrap_or_else(|e| {
        eprintln!("wac-obs-dump: {e}");
        std::process::exit(1)
    });
    let mapper = ActionMapper::for_task(&config.task, &config.airframe);
    let text = std::fs::read_to_string(&args[2]).unwrap_or_else(|e| {
        eprintln!("wac-obs-dump: {}: {e}", args[2]);
        std::process::exit(1)
    });
    let names = wac::observation::layout_names(config.observation.layout);
    println!("step,{},a0,a1,a2,a3,u0,u1,u2,u3", names.join(","));
    let mut step = 0;
    for line in text.lines() {
        let vals: Vec<f64> = match line.split(',').map(|s| s.trim().parse()).collect() {
            Ok(v) => v,
            Err(_) => continue, // the header
        };
        assert_eq!(vals.len(), 16, "row {step}: 16 values expected");
        let o: Obs = std::array::from_fn(|i| vals[i]);
        let a = policy.action(&o);
        let u = mapper.volts(&a);
        step += 1;
        let row: Vec<String> = policy
            .last_input()
            .iter()
            .chain(a.iter())
            .chain(u.iter())
            .map(|x| format!("{x:e}"))
            .collect();
        println!("{step},{}", row.join(","));
    }
}
