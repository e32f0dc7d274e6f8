//! The `upgrade` command: converts database files of an older format version in place.

use anyhow::Result;
use latticedb::db::upgrade::{upgrade_file, Upgrade};
use std::path::PathBuf;

#[derive(clap::Args)]
pub(crate) struct UpgradeArgs {
    /// The database files to convert (each is replaced atomically; a file already of the
    /// current version is checked and left alone).
    #[arg(required = true)]
    pub(crate) files: Vec<PathBuf>,
}

pub(crate) fn upgrade_command(args: &UpgradeArgs) -> Result<()> {
    for file in &args.files {
        match upgrade_file(file)? {
            Upgrade::AlreadyCurrent => outln!(
                "{}: already format version {}, unchanged",
                file.display(),
                latticedb::db::FORMAT_VERSION
            ),
            Upgrade::Converted { from } => outln!(
                "{}: converted from format version {from} to {}",
                file.display(),
                latticedb::db::FORMAT_VERSION
            ),
        }
    }
    Ok(())
}
