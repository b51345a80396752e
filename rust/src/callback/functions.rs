//! A controller and a disturbance given as the caller's fallible functions (Python's, in the
//! binding): their outputs are checked here, and the caller's own error `E` is kept (the
//! first one) for the caller to raise again after the run, which stops at the sample.

use crate::control::{Controller, LawOutput, Memory, TrackingErrors};
use crate::dynamics::hybrid::HybridState;
use crate::error::{Error, Result};
use crate::state::TautState;
use crate::vehicle::DisturbanceFn;
use crate::vehicle::External;
use nalgebra::Vector3;
use std::sync::Mutex;

/// The first error a caller's function returned (later ones are dropped).
pub struct FirstError<E>(Mutex<Option<E>>);

impl<E> Default for FirstError<E> {
    fn default() -> Self {
        FirstError(Mutex::new(None))
    }
}

impl<E> FirstError<E> {
    /// Keeps `e` unless an error is kept already.
    pub fn keep(&self, e: E) {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(e);
    }

    /// The kept error, emptying the slot.
    pub fn take(&self) -> Option<E> {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).take()
    }
}

/// How a controller object given from outside Rust (Python) is driven, from what it has:
/// its `compute(t, state)` method when it has one, else the object itself called; `reset()`
/// is called on a reset only for an object driven by its method (a plain callable has no
/// memory the core could clear).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectCall {
    /// `obj.compute(t, state)`.
    Method,
    /// `obj(t, state)`.
    Call,
}

impl ObjectCall {
    /// The method's name, `"compute"`.
    pub const METHOD: &'static str = "compute";

    /// The way to drive an object that has the method `has_method` and is `callable`; None:
    /// neither, the object is refused.
    pub fn of(has_method: bool, callable: bool) -> Option<Self> {
        match (has_method, callable) {
            (true, _) => Some(ObjectCall::Method),
            (false, true) => Some(ObjectCall::Call),
            (false, false) => None,
        }
    }

    /// Whether a reset calls the object's `reset()` (when it has a callable one).
    pub fn resets(self) -> bool {
        self == ObjectCall::Method
    }
}

/// A controller of the caller's `law(t, state) -> (thrust, moment)` and `reset()`, without
/// memory of its own; a non-finite output stops the run, the caller's error is kept.
pub struct FnController<L, R, E> {
    law: L,
    reset: R,
    error: FirstError<E>,
}

impl<L, R, E> FnController<L, R, E> {
    /// The controller of `law` and `reset`.
    pub fn new(law: L, reset: R) -> Self {
        FnController { law, reset, error: FirstError::default() }
    }

    /// The first error `law` or `reset` returned.
    pub fn take_error(&self) -> Option<E> {
        self.error.take()
    }
}

impl<L, R, E> Controller for FnController<L, R, E>
where
    L: Fn(f64, &TautState) -> std::result::Result<(f64, Vector3<f64>), E> + Send,
    R: FnMut() -> std::result::Result<(), E> + Send,
    E: Send,
{
    fn law(&self, t: f64, s: &TautState, _mem: &Memory) -> Result<LawOutput> {
        match (self.law)(t, s) {
            Ok((f, m)) if f.is_finite() && m.iter().all(|x| x.is_finite()) => {
                Ok(LawOutput { thrust: f, moment: m, w2c: None, errors: TrackingErrors::default(), internals: Default::default() })
            }
            Ok((f, m)) => Err(Error::invalid(
                "controller output",
                format!("thrust = {f}, moment = {}", crate::error::fmt_vec(m.as_slice())),
                "finite",
            )),
            Err(e) => {
                self.error.keep(e);
                Err(Error::invalid("controller", "an exception", "no exception (re-raised)"))
            }
        }
    }

    fn memory(&self) -> Memory {
        Memory::default()
    }

    fn set_memory(&mut self, _mem: Memory, _errors: TrackingErrors) {}

    fn reset(&mut self) {
        if let Err(e) = (self.reset)() {
            self.error.keep(e);
        }
    }
}

/// Why a caller's disturbance function gave no forces: its own error, or a malformed
/// return (why, in words).
pub enum Returned<E> {
    /// The function's error (kept, with the time).
    Error(E),
    /// The return was not three 3-vectors: what it was.
    Malformed(String),
}

/// The caller's function of the time and the true state.
pub type DisturbanceFnBox<E> = Box<dyn Fn(f64, &HybridState) -> std::result::Result<[[f64; 3]; 3], Returned<E>> + Send + Sync>;

/// A [`DisturbanceFn`] of the caller's `f(t, state) -> (force_quad, moment, force_load)`;
/// its error is kept with the time of the sample.
pub struct FnDisturbance<E> {
    f: DisturbanceFnBox<E>,
    error: FirstError<(E, f64)>,
}

impl<E> FnDisturbance<E> {
    /// The disturbance of `f`.
    pub fn new(f: DisturbanceFnBox<E>) -> Self {
        FnDisturbance { f, error: FirstError::default() }
    }

    /// The first error `f` returned, with the time (s) of its sample.
    pub fn take_error(&self) -> Option<(E, f64)> {
        self.error.take()
    }
}

impl<E: Send> DisturbanceFn for FnDisturbance<E> {
    fn at(&self, t: f64, x: &HybridState) -> Result<External> {
        match (self.f)(t, x) {
            Ok([fq, m, fl]) => Ok(External { force_quad: fq.into(), moment: m.into(), force_load: fl.into() }),
            Err(Returned::Error(e)) => {
                self.error.keep((e, t));
                Err(Error::invalid("disturbance callback", "an exception", "no exception (re-raised)"))
            }
            Err(Returned::Malformed(why)) => {
                let expected = "(force_quad (3,) N, moment (3,) N m, force_load (3,) N)";
                Err(Error::invalid(format!("the disturbance callback's return at t = {t} s"), why, expected))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hover() -> TautState {
        TautState::hover(Vector3::zeros(), 0.0)
    }

    /// A method wins over being callable; neither is refused; only the method form resets.
    #[test]
    fn object_call_prefers_the_method() {
        assert_eq!(ObjectCall::of(true, true), Some(ObjectCall::Method));
        assert_eq!(ObjectCall::of(true, false), Some(ObjectCall::Method));
        assert_eq!(ObjectCall::of(false, true), Some(ObjectCall::Call));
        assert_eq!(ObjectCall::of(false, false), None);
        assert!(ObjectCall::Method.resets() && !ObjectCall::Call.resets());
    }

    /// A finite output passes unchanged; a non-finite one and the caller's error stop the
    /// run, the first error kept (a second one dropped), `reset`'s error kept too.
    #[test]
    fn controller_checks_and_keeps() {
        let law = |t: f64, _: &TautState| match t {
            t if t < 1.0 => Ok((t, Vector3::new(1.0, 2.0, 3.0))),
            t if t < 2.0 => Ok((f64::NAN, Vector3::zeros())),
            t => Err(t as i32),
        };
        let mut c = FnController::new(law, || Err(-1));
        let out = c.law(0.5, &hover(), &Memory::default()).unwrap();
        assert_eq!((out.thrust, out.moment), (0.5, Vector3::new(1.0, 2.0, 3.0)));
        assert!(c.law(1.5, &hover(), &Memory::default()).unwrap_err().to_string().contains("controller output"));
        assert!(c.take_error().is_none());
        assert!(c.law(2.0, &hover(), &Memory::default()).is_err());
        assert!(c.law(3.0, &hover(), &Memory::default()).is_err());
        assert_eq!(c.take_error(), Some(2));
        c.reset();
        assert_eq!(c.take_error(), Some(-1));
    }

    /// The forces come through in order; a malformed return names the time; the caller's
    /// error is kept with the time of its sample.
    #[test]
    fn disturbance_returns() {
        let f: DisturbanceFnBox<&str> = Box::new(|t, _| match t {
            t if t < 1.0 => Ok([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]]),
            t if t < 2.0 => Err(Returned::Malformed("a str".into())),
            _ => Err(Returned::Error("boom")),
        });
        let d = FnDisturbance::new(f);
        let x = HybridState::Taut(hover());
        let e = d.at(0.0, &x).unwrap();
        assert_eq!((e.force_quad.x, e.moment.y, e.force_load.z), (1.0, 2.0, 3.0));
        assert!(d.at(1.5, &x).unwrap_err().to_string().contains("at t = 1.5 s"));
        assert!(d.take_error().is_none());
        assert!(d.at(2.5, &x).is_err());
        assert_eq!(d.take_error(), Some(("boom", 2.5)));
    }
}
