//! Makes every binary that links libtorch find it at run time without
//! LD_LIBRARY_PATH: torch-sys reports the library directory
//! (DEP_TCH_LIBTORCH_LIB, from pip's torch with LIBTORCH_USE_PYTORCH=1);
//! this crate's own tests get it as an rpath, and the binaries of the crates
//! that depend on this one read DEP_CAPFARM_DQN_RPATH in their build.rs.
fn main() {
    println!("cargo:rerun-if-env-changed=DEP_TCH_LIBTORCH_LIB");
    if let Ok(dir) = std::env::var("DEP_TCH_LIBTORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        println!("cargo:rpath={dir}");
    }
}
