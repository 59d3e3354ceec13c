//! Records the git revision the binary was built from (for trace headers). An explicit
//! `HISTNAV_GIT_REVISION` wins (scripts/record-traces.sh names the commit the shipped
//! traces were recorded on, not a `-dirty` working tree).
fn main() {
    println!("cargo:rerun-if-env-changed=HISTNAV_GIT_REVISION");
    if let Ok(rev) = std::env::var("HISTNAV_GIT_REVISION") {
        if !rev.is_empty() {
            println!("cargo:rustc-env=HISTNAV_GIT_REVISION={rev}");
            return;
        }
    }
    let rev = std::process::Command::new("git")
        .args(["describe", "--always", "--dirty", "--abbrev=12"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=HISTNAV_GIT_REVISION={rev}");
    println!("cargo:rerun-if-changed=.git/HEAD");
    println!("cargo:rerun-if-changed=.git/index");
}
