use std::time::Instant;
use tosc::geom::hpr::{HprRadius, hpr};
#[test]
fn timing() {
    let mesh = tosc::cloud::io::read_mesh(std::path::Path::new(
        "/work/shared/data/objects/robosuite_bottle.stl",
    ))
    .unwrap();
    for n in [2048usize, 100_000] {
        let cloud = tosc::geom::sampling::sample_mesh(&mesh, n, 1).unwrap();
        let c: [f32; 3] = {
            let mut s = [0.0f32; 3];
            for p in &cloud.positions {
                for k in 0..3 {
                    s[k] += p[k];
                }
            }
            s.map(|x| x / n as f32)
        };
        let cam = [c[0] + 0.5, c[1], c[2]];
        for g in [1.0f32, 2.0, 3.0] {
            let t = Instant::now();
            let v = hpr(&cloud.positions, cam, HprRadius::Gamma(g)).unwrap();
            println!(
                "n={n} g={g} {:.2} ms visible={}",
                t.elapsed().as_secs_f64() * 1e3,
                v.len()
            );
        }
    }
}
