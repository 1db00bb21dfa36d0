//! With no usable adapter the renderer says what to do instead of panicking. (Its own test
//! binary: it changes the environment, which must not race other tests.)

#[test]
fn no_matching_adapter_is_a_clear_error() {
    // SAFETY: the only test of this process; nothing else reads the environment meanwhile.
    unsafe { std::env::set_var("WGPU_ADAPTER_NAME", "no-such-adapter-xyz") };
    let e = sim::render::Gpu::new().unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, sim::render::RenderError::NoAdapter(_)), "{msg}");
    assert!(msg.contains("no-such-adapter-xyz"), "{msg}");
}
