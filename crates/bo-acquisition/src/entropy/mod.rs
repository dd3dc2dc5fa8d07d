//! The information-about-the-argmax baselines of thesis ch. 6 §2.7 (cargo feature
//! `entropy-baselines`): predictive entropy search ([`Pes`], Hernández-Lobato et al. 2014) and
//! entropy search ([`Es`], Hennig & Schuler 2012). Both maximise `I({x, y}; x* | D_t)`; the
//! chapter's claim is that MES is far cheaper at equal or better regret.

mod es;
mod pes;

pub use es::{Es, EsConfig};
pub use pes::{soft_exceed, truncated_below_star_var, Pes, PesConfig, StarMoments};

#[cfg(test)]
mod tests;
