//! # dpik-py-macros: `#[guarded]`
//!
//! pyo3 turns a Rust panic that reaches one of its trampolines into
//! `pyo3_runtime.PanicException`, a `BaseException` that `except Exception`
//! does not catch. `#[guarded]`, put above `#[pymethods]` or `#[pyfunction]`,
//! runs the body of every function it covers inside
//! [`std::panic::catch_unwind`] and turns a panic into the `PyErr` that
//! `crate::convert::panicked` makes of its payload (`dpik.InternalError`, a
//! `DpikError`). A function that returns `T` rather than `PyResult<T>`
//! returns `PyResult<T>` once guarded; Python sees the same value.

use proc_macro::TokenStream;
use proc_macro2::TokenStream as Tokens;
use quote::quote;
use syn::{parse_macro_input, Block, ImplItem, Item, ReturnType, Signature, Type};

/// Guards every function of a `#[pymethods]` impl, or one `#[pyfunction]`
/// (see the crate's doc). Goes above the pyo3 attribute.
#[proc_macro_attribute]
pub fn guarded(attr: TokenStream, item: TokenStream) -> TokenStream {
    if !attr.is_empty() {
        return syn::Error::new(
            Tokens::from(attr)
                .into_iter()
                .next()
                .map_or_else(proc_macro2::Span::call_site, |t| t.span()),
            "#[guarded] takes no arguments",
        )
        .to_compile_error()
        .into();
    }
    let mut item = parse_macro_input!(item as Item);
    match &mut item {
        Item::Impl(block) => {
            for member in &mut block.items {
                if let ImplItem::Fn(f) = member {
                    guard(&mut f.sig, &mut f.block);
                }
            }
        }
        Item::Fn(f) => guard(&mut f.sig, &mut f.block),
        other => {
            return syn::Error::new_spanned(
                other,
                "#[guarded] goes on a #[pymethods] impl block or a #[pyfunction]",
            )
            .to_compile_error()
            .into()
        }
    }
    quote!(#item).into()
}

/// Whether `ty` is a `Result` already (`PyResult<T>` or `Result<T, E>`).
fn is_result(ty: &Type) -> bool {
    match ty {
        Type::Path(p) => p
            .path
            .segments
            .last()
            .is_some_and(|s| s.ident == "PyResult" || s.ident == "Result"),
        _ => false,
    }
}

/// Rewrites `body` as `catch_unwind(|| body)`, the panic made a `PyErr`,
/// and the return type `PyResult` if it was not a `Result`.
fn guard(sig: &mut Signature, block: &mut Block) {
    let body = &*block;
    // The body stays the body of a closure of the function's own return
    // type, so that its `return`s and `?`s mean what they meant.
    let (output, guarded): (Tokens, Block) = match &sig.output {
        ReturnType::Type(_, ty) if is_result(ty) => (
            quote!(#ty),
            syn::parse_quote!({
                ::std::panic::catch_unwind(::std::panic::AssertUnwindSafe(|| -> #ty #body))
                    .unwrap_or_else(|payload| Err(crate::convert::panicked(payload)))
            }),
        ),
        other => {
            let ty = match other {
                ReturnType::Type(_, ty) => quote!(#ty),
                ReturnType::Default => quote!(()),
            };
            (
                quote!(::pyo3::PyResult<#ty>),
                syn::parse_quote!({
                    ::std::panic::catch_unwind(::std::panic::AssertUnwindSafe(|| -> #ty #body))
                        .map_err(crate::convert::panicked)
                }),
            )
        }
    };
    sig.output = syn::parse_quote!(-> #output);
    *block = guarded;
}
