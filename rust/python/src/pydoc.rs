//! `pydoc!(Gains.kx)`: the docstring of a Python name, read from `python/offsetquad/_core.pyi`
//! by `rust/python/build.rs` (issue 14: the stub is the one source of the module's
//! docstrings; the binding writes `#[doc = pydoc!(...)]` instead of `///` copies).

include!(concat!(env!("OUT_DIR"), "/pydoc.rs"));
