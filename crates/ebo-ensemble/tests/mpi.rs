//! `mpirun -n 2` on loopback returns the same batch as the rayon run (feature `mpi`).
#![cfg(feature = "mpi")]

#[test]
fn mpirun_two_ranks_gives_the_rayon_batch() {
    let exe = env!("CARGO_BIN_EXE_ebo-mpi-check");
    let out = std::process::Command::new("mpirun")
        .args(["-n", "2", "--oversubscribe", "--allow-run-as-root", exe])
        .env("OMPI_MCA_btl", "self,tcp")
        .output()
        .expect("mpirun is installed (apt-get install openmpi-bin libopenmpi-dev)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "mpirun failed:\n{stdout}\n{stderr}");
    assert!(stdout.contains("over 2 ranks"), "{stdout}");
    assert!(stdout.contains("MPI batch == rayon batch"), "{stdout}");
}
