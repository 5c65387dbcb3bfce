//! Compiles `proto/buoy/v1/*.proto` with protox (no system `protoc`) and generates the tonic
//! services plus a file descriptor set for gRPC reflection.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = ["proto/buoy/v1/replay.proto", "proto/buoy/v1/policy.proto"];
    for f in files {
        println!("cargo:rerun-if-changed={f}");
    }
    let fds = protox::compile(files, ["proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("buoy_v1_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    // The status messages operators read (`buoy status`) serialise to JSON as they are.
    let mut cfg = tonic_prost_build::configure().bytes(".");
    for m in [
        "LearnerStatus",
        "ActorView",
        "InfoResponse",
        "RateLimiterInfo",
    ] {
        cfg = cfg.type_attribute(format!("buoy.v1.{m}"), "#[derive(serde::Serialize)]");
    }
    cfg.compile_fds(fds)?;
    Ok(())
}
