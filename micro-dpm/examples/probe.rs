use micro_dpm::bed::{Bed, BedParams};
use schemas::scene::Scene;
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let mode = std::env::args().nth(2).unwrap_or("frozen".into());
    let scene = Scene::from_file(std::path::Path::new(&path)).unwrap();
    let params = BedParams::from_scene(&scene).unwrap();
    let mut bed = Bed::new(params).unwrap();
    bed.spheres.tc_s = std::env::var("TC").map(|v| v.parse().unwrap()).unwrap_or(0.0);
    // settle: let particles fall with no gas for a while? use frozen gas-only steps
    if mode == "frozen" {
        for s in 0..2000u64 {
            let v: Vec<_> = bed.spheres.v.clone();
            bed.kick().unwrap();
            bed.spheres.v = v; // undo the kick: particles at rest
            bed.gas.step(1e-4, s).unwrap();
            if s % 500 == 0 { println!("step {s} dp {:.2} its {}", bed.gas.bottom_pressure(), bed.gas.last_iterations); }
        }
        let g = bed.gas.grid;
        for k in 0..g.nz { let c = g.cell(g.nx/2, k); println!("k {k} eps {:.3} p {:.2} w {:.3}", bed.gas.eps[c], bed.gas.p[c], bed.gas.w[g.w_face(g.nx/2,k)]); }
        println!("weight {:.2}", bed.weight_per_area_pa());
    } else {
        let steps: u64 = mode.parse().unwrap();
        let t0 = std::time::Instant::now();
        let mut last = (0u64, 0u64);
        for s in 0..steps {
            if let Err(e) = bed.flow_step(false) { println!("{e}"); break; }
            if s % 200 == 0 {
                let sp = &bed.spheres;
                let n = sp.len() as f64;
                let zm: f64 = sp.x.iter().map(|x| x.z).sum::<f64>() / n;
                let vmax = sp.v.iter().map(|v| v.norm()).fold(0.0, f64::max);
                println!("t {:.3} dp {:7.1} zmean {:.4} coll/step {:8.0} wall/step {:7.0} vmax {:.3} its {} wall {:.1}s", bed.time_s(), bed.gas.bottom_pressure(), zm, (sp.collisions - last.0) as f64 / 200.0, (sp.wall_collisions - last.1) as f64/200.0, vmax, bed.gas.last_iterations, t0.elapsed().as_secs_f64());
                last = (sp.collisions, sp.wall_collisions);
            }
        }
        println!("weight {:.2}", bed.weight_per_area_pa());
    }
}
