//! indicatif progress for training: one bar per epoch with the running loss and the ETA.

use indicatif::{ProgressBar, ProgressStyle};
use tracing::info;

use trainer::model::EpochRecord;
use trainer::train::Progress;

/// indicatif progress: one bar per epoch with the running loss and the ETA.
pub struct Bars {
    pub bar: Option<ProgressBar>,
    pub max_epochs: usize,
}

impl Progress for Bars {
    fn epoch_start(&mut self, epoch: usize, batches: usize, done: usize) {
        let bar = ProgressBar::new(batches as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} batches  loss {msg}  {elapsed} ETA {eta}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_prefix(format!("epoch {}/{}", epoch + 1, self.max_epochs));
        bar.set_position(done as u64);
        self.bar = Some(bar);
    }

    fn batch(&mut self, loss: f64) {
        if let Some(b) = &self.bar {
            b.set_message(format!("{loss:.4e}"));
            b.inc(1);
        }
    }

    fn epoch_end(&mut self, r: &EpochRecord) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
        info!(
            epoch = r.epoch + 1,
            train_loss = r.train_loss,
            val_loss = r.val_loss,
            seconds = r.seconds,
            "epoch done"
        );
    }
}
