//! The plumbing `Gains`, `Params` and the controllers share (issue 14: the binding only
//! converts; what the fields are is `offsetquad::present`, shown as the core's result tree
//! `fields::Value`): reading keywords as the core's [`Kind`]s, the `value_class!` block (getters, `to_dict`, `from_dict`, `replace`, `__repr__`, `__eq__`,
//! `__reduce__`) and `ctor!` (a controller's constructor arguments).

use crate::convert::{array, float, is_array_like, vec3, Any, Opt};
use crate::errors::PyResult;
use offsetquad::present::{Field, Kind};

/// Reads the keywords `args` (None: omitted) as the core's `fields` (name, kind), in order.
pub fn read_fields<const N: usize>(args: [Opt; N], fields: &[(&str, Kind); N]) -> PyResult<[Option<Field>; N]> {
    let mut out = [None; N];
    for ((o, a), (name, kind)) in out.iter_mut().zip(args).zip(fields) {
        *o = a.map(|x| read(x, name, *kind)).transpose()?;
    }
    Ok(out)
}

/// One keyword `name` of `kind`.
pub(crate) fn read(x: &Any, name: &str, kind: Kind) -> PyResult<Field> {
    Ok(match kind {
        Kind::Num => Field::Num(float(x, name)?),
        Kind::NumOrVec3 if !is_array_like(x) => Field::Num(float(x, name)?),
        Kind::NumOrVec3 | Kind::Vec3 => Field::Vec3(vec3(x, name)?.into()),
        Kind::Vec3OrMat3(_) => {
            let a = array(x, name)?;
            kind.from_array(name, &a.shape, &a.data())?
        }
    })
}

/// The methods of a frozen value class `$py` (Python name `$class`) around a core value `inner`
/// with named fields (`$fields`: the core's keywords and kinds; `inner.fields()` its
/// `to_dict`): `to_dict`, `from_dict`, `replace`, the getters `get name = field` (the core
/// field, shown as a float or array), `__repr__`, `__eq__`, `__reduce__`, then `$body`. The
/// docstrings are the stub's `$class.to_dict`, `$class.name`, ... (`pydoc!`).
macro_rules! value_class {
    ($py:ident($class:ident, $fields:expr) { $(get $name:ident = $field:ident;)* } $($body:tt)*) => {
        #[pymethods]
        impl $py {
            $($body)*

            #[doc = pydoc!($class . to_dict)]
            fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, ::pyo3::types::PyDict>> {
                $crate::args_sim::dict(py, ::offsetquad::present::dict(self.inner.fields(), false))
            }

            #[doc = pydoc!($class . from_dict)]
            #[classmethod]
            fn from_dict<'py>(cls: &Bound<'py, ::pyo3::types::PyType>, d: &$crate::convert::Any<'py>) -> PyResult<$crate::convert::Any<'py>> {
                $crate::value::from_dict(cls, d, &$fields.map(|(k, _)| k))
            }

            #[doc = pydoc!($class . replace)]
            #[pyo3(signature = (**changes))]
            fn replace<'py>(
                slf: &Bound<'py, Self>,
                changes: Option<&Bound<'py, ::pyo3::types::PyDict>>,
            ) -> PyResult<$crate::convert::Any<'py>> {
                $crate::value::replace(slf.as_any(), slf.get().to_dict(slf.py())?, changes, &$fields.map(|(k, _)| k))
            }

            $(
                #[doc = pydoc!($class . $name)]
                #[getter]
                #[allow(non_snake_case)]
                fn $name<'py>(&self, py: Python<'py>) -> PyResult<$crate::convert::Any<'py>> {
                    $crate::args_sim::to_py(py, ::offsetquad::present::Field::from(self.inner.$field).value(true))
                }
            )*

            fn __repr__(slf: &Bound<'_, Self>) -> PyResult<String> {
                $crate::value::repr(slf.as_any(), &slf.get().to_dict(slf.py())?, &[])
            }

            fn __eq__(&self, other: &$crate::convert::Any) -> bool {
                other.cast::<$py>().map(|o| o.get().inner == self.inner).unwrap_or(false)
            }

            #[doc = pydoc!($class . __reduce__)]
            fn __reduce__<'py>(
                slf: &Bound<'py, Self>,
            ) -> PyResult<(Bound<'py, ::pyo3::types::PyType>, Bound<'py, ::pyo3::types::PyTuple>)> {
                $crate::value::reduce(slf.as_any(), &slf.get().to_dict(slf.py())?)
            }
        }
    };
}
pub(crate) use value_class;

/// The constructor arguments `$arg` (each under its own name, as a plain Python value) as a
/// [`crate::value::Ctor`] whose `repr` shows `$shown`.
macro_rules! ctor {
    ($py:expr; $($arg:ident),+; show $($shown:ident),+) => {
        $crate::value::Ctor::new($py, [$((stringify!($arg), $crate::value::plain($py, $arg)?)),+])?
            .show($py, &[$(stringify!($shown)),+], [])
    };
}
pub(crate) use ctor;
