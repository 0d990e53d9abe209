//! Decoding one 500 Hz data package of ur_rtde's default receive recipe (58 fields):
//! framing (`rtde::parse`), recipe id split, and typing every value into a caller's buffer.

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use hp_rtde::rtde::{self, Recipe, Value, UR_RTDE_RECEIVE_RECIPE};

fn package(recipe: &Recipe) -> Vec<u8> {
    let values: Vec<Value> = recipe
        .fields()
        .iter()
        .enumerate()
        .map(|(i, f)| match f.ty.zero() {
            Value::Double(_) => Value::Double(i as f64 * 0.5),
            Value::Vector6d(_) => Value::Vector6d([i as f64 * 0.1; 6]),
            v => v,
        })
        .collect();
    let mut wire = Vec::new();
    rtde::encode_data(Some(1), recipe, &values, &mut wire).unwrap();
    wire
}

fn bench(c: &mut Criterion) {
    let recipe = Recipe::from_names(&UR_RTDE_RECEIVE_RECIPE).unwrap();
    let wire = package(&recipe);
    let mut out = recipe.zero_values();
    let mut g = c.benchmark_group("rtde");
    g.throughput(Throughput::Bytes(wire.len() as u64));
    g.bench_function("decode_ur_rtde_receive_58_fields", |b| {
        b.iter(|| {
            let (frame, _) = rtde::parse(black_box(&wire)).unwrap();
            let (id, values) = rtde::split_data(frame.payload, true).unwrap();
            rtde::decode_values(id, values, &recipe, &mut out).unwrap();
            black_box(&out);
        })
    });
    let values = out.clone();
    let mut buf = Vec::with_capacity(wire.len());
    g.bench_function("encode_ur_rtde_receive_58_fields", |b| {
        b.iter(|| {
            buf.clear();
            rtde::encode_data(Some(1), &recipe, black_box(&values), &mut buf).unwrap();
            black_box(&buf);
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
