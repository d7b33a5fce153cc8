// clarabel's `blas-src`/`lapack-src` features leave the BLAS backend to us: link Debian's
// system OpenBLAS (libopenblas-dev, installed by scripts/setup-system.sh) instead of letting
// openblas-src download and build it, which fails offline.
fn main() {
    println!("cargo:rustc-link-lib=dylib=openblas");
}
