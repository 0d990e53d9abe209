//! Decoding a data package into a caller's value buffer allocates nothing: counted by a
//! global allocator in this test binary.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use hp_rtde::rtde::{self, Recipe, Value, UR_RTDE_RECEIVE_RECIPE};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn decoding_the_58_field_recipe_allocates_nothing() {
    let recipe = Recipe::from_names(&UR_RTDE_RECEIVE_RECIPE).unwrap();
    assert_eq!(recipe.len(), 58);
    let values: Vec<Value> = recipe.zero_values();
    let mut wire = Vec::new();
    rtde::encode_data(Some(1), &recipe, &values, &mut wire).unwrap();
    let mut out = recipe.zero_values();
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..100 {
        let (frame, _) = rtde::parse(&wire).unwrap();
        let (id, bytes) = rtde::split_data(frame.payload, true).unwrap();
        rtde::decode_values(id, bytes, &recipe, &mut out).unwrap();
    }
    assert_eq!(ALLOCS.load(Ordering::SeqCst) - before, 0);
    assert_eq!(out, values);
}
