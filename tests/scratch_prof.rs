#![allow(missing_docs)]
use std::time::Instant;
#[test]
fn prof() {
    let m = tosc::cloud::io::read_mesh(std::path::Path::new(
        "/work/shared/data/objects/robosuite_bottle.stl",
    ))
    .unwrap();
    let c = tosc::geom::sampling::sample_mesh(&m, 100_000, 1).unwrap();
    for _ in 0..3 {
        let t = Instant::now();
        let n = tosc::geom::normals::estimate_normals(
            &c.positions,
            16,
            tosc::geom::normals::NormalOrientation::Unoriented,
        )
        .unwrap();
        println!(
            "normals {:.1} ms {}",
            t.elapsed().as_secs_f64() * 1e3,
            n.len()
        );
        let t = Instant::now();
        let f = tosc::geom::sampling::fps(&c.positions, 2048, 0).unwrap();
        println!("fps {:.1} ms {}", t.elapsed().as_secs_f64() * 1e3, f.len());
        let t = Instant::now();
        let tree = tosc::geom::kdtree::KdTree::new(&c.positions);
        println!("tree {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let k = tree.knn_all(&c.positions, 16);
        println!(
            "knn_all {:.1} ms {}",
            t.elapsed().as_secs_f64() * 1e3,
            k.len()
        );
    }
}
