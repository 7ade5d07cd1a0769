//! With the `dqn` feature, libtorch's directory goes into this crate's
//! binaries' rpath (from capfarm-dqn's build.rs), so they run without
//! LD_LIBRARY_PATH. Without it, nothing.
fn main() {
    println!("cargo:rerun-if-env-changed=DEP_CAPFARM_DQN_RPATH");
    if let Ok(dir) = std::env::var("DEP_CAPFARM_DQN_RPATH") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
