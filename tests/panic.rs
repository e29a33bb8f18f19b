//! A panic that no node catches: the hook `main` installs records it without printing, and the
//! line `main` prints names what failed and where and asks for a report. In its own test
//! binary, since the hook is global to the process.

#[test]
fn an_uncaught_panic_reads_as_one_line_naming_it_and_where() {
    wavedb::app::panics::install_hook();
    let line = line!() + 1;
    let p = std::panic::catch_unwind(|| panic!("the grid has {} cells", 0)).unwrap_err();
    let text = wavedb::app::panics::report(&*p);
    assert_eq!(
        text,
        format!(
            "error: internal error: the grid has 0 cells (at tests/panic.rs:{line}). This is a \
             bug in wavedb: please report it with the command line and the pipeline file that \
             caused it"
        )
    );
    assert_eq!(text.lines().count(), 1);
    // A panic on another thread (a rayon worker) is recorded there and reported here.
    let p = std::thread::spawn(|| panic!("on a worker"))
        .join()
        .unwrap_err();
    assert!(wavedb::app::panics::report(&*p).contains("on a worker (at tests/panic.rs:"));
    // Without a record (the hook not run), the payload alone.
    assert!(wavedb::app::panics::report(&"plain").contains("internal error: plain."));
}
