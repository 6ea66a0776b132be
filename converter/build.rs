//! With the `usd` feature the binary embeds Python. An rpath to the libpython it was built
//! against makes it load that one, not another Python of the same version on the loader
//! path, and the interpreter's path is kept so error messages can name it.
fn main() {
    #[cfg(feature = "usd")]
    {
        pyo3_build_config::add_libpython_rpath_link_args();
        let config = pyo3_build_config::get();
        let python = config.executable().map(|p| p.to_string()).unwrap_or_else(|| "python3".to_string());
        println!("cargo:rustc-env=RIGMO_BUILD_PYTHON={python}");
        println!("cargo:rerun-if-changed=build.rs");
    }
}
