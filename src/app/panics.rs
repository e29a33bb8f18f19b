//! What a panic shows the user. A panic inside a node is caught by the engine and reported as
//! that node's failure, one line; any other panic reaches `main`, which prints one line naming
//! what failed and where, asks for a report, and exits 101 (apart from 1, a failed run, and 2,
//! bad input). Neither prints a backtrace.

use std::sync::Mutex;

/// The message and location of the latest panic, recorded by the hook: a panic on a rayon
/// worker reaches `main` as a payload without its location.
static LAST: Mutex<Option<String>> = Mutex::new(None);

/// Installs the hook: it records the panic (and logs it at debug level) instead of printing.
pub fn install_hook() {
    std::panic::set_hook(Box::new(|info| {
        let what = crate::engine::exec::panic_text(info.payload());
        let text = match info.location() {
            Some(l) => format!("{what} (at {}:{})", l.file(), l.line()),
            None => what,
        };
        tracing::debug!("panic: {text}");
        if let Ok(mut last) = LAST.lock() {
            *last = Some(text);
        }
    }));
}

/// The line `main` prints for a panic that no node caught, from its payload and what the hook
/// recorded.
pub fn report(payload: &(dyn std::any::Any + Send)) -> String {
    let recorded = LAST.lock().ok().and_then(|mut l| l.take());
    let what = recorded.unwrap_or_else(|| crate::engine::exec::panic_text(payload));
    format!(
        "error: internal error: {what}. This is a bug in wavedb: please report it with the \
         command line and the pipeline file that caused it"
    )
}
