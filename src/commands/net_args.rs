//! The network and schedule options that the lighting-effects and removal training
//! commands share (the small U-Nets of the decomposition, trained at 128x256 first).

/// Size of the network, batch, training height and learning-rate schedule.
#[derive(clap::Args, Clone, Debug)]
pub struct SmallNetArgs {
    #[arg(long, default_value_t = 300)]
    pub steps: u64,
    #[arg(long, default_value_t = 4)]
    pub batch: usize,
    /// Training height (width = 2 x height).
    #[arg(long, default_value_t = 128)]
    pub height: usize,
    #[arg(long, value_delimiter = ',', default_value = "16,32,64")]
    pub channels: Vec<usize>,
    #[arg(long, default_value_t = 64)]
    pub bottleneck: usize,
    /// (Generator) learning rate, cosine decay to 5%.
    #[arg(long, default_value_t = 2e-3)]
    pub lr: f64,
}
