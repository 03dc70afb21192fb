//! The few file operations a recorder needs, behind a trait, so that tests can put a full
//! disk or a power cut under it:
//!
//! - [`RealStorage`]: `std::fs` (`sync` is `fdatasync`, `sync_dir` fsyncs the directory);
//! - [`ByteBudget`]: any storage whose writes fail with [`io::ErrorKind::StorageFull`] once a
//!   number of bytes has been written (the bytes that still fit are written first, as a
//!   filling disk does);
//! - [`PowerCut`]: an in-memory file system that keeps what a power cut would leave: a file's
//!   bytes up to its last `sync`, a directory's entries (created files, renames) as of its last
//!   `sync_dir` (POSIX: a new name is durable only once its directory is synced).
//!   [`PowerCut::materialize`] writes that durable state out as real files for a reader.

use std::collections::{BTreeMap, HashMap};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// A file open for writing.
pub trait StorageFile: Write + Send {
    /// Makes the bytes written so far durable (`fdatasync`).
    fn sync(&mut self) -> io::Result<()>;
}

/// Where a recorder's files go.
pub trait Storage: Send + Sync {
    /// Creates `dir` and its missing parents.
    fn create_dir_all(&self, dir: &Path) -> io::Result<()>;
    /// Creates `path` for writing, truncating an existing file.
    fn create(&self, path: &Path) -> io::Result<Box<dyn StorageFile>>;
    /// Renames `from` onto `to`, replacing it atomically.
    fn rename(&self, from: &Path, to: &Path) -> io::Result<()>;
    /// Makes the directory's entries durable (the names created or renamed in it).
    fn sync_dir(&self, dir: &Path) -> io::Result<()>;
    /// True when something exists at `path`.
    fn exists(&self, path: &Path) -> bool;
}

/// The real file system.
#[derive(Copy, Clone, Debug, Default)]
pub struct RealStorage;

struct RealFile(std::fs::File);

impl Write for RealFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.0.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl StorageFile for RealFile {
    fn sync(&mut self) -> io::Result<()> {
        self.0.sync_data()
    }
}

impl Storage for RealStorage {
    fn create_dir_all(&self, dir: &Path) -> io::Result<()> {
        std::fs::create_dir_all(dir)
    }
    fn create(&self, path: &Path) -> io::Result<Box<dyn StorageFile>> {
        Ok(Box::new(RealFile(std::fs::File::create(path)?)))
    }
    fn rename(&self, from: &Path, to: &Path) -> io::Result<()> {
        std::fs::rename(from, to)
    }
    fn sync_dir(&self, dir: &Path) -> io::Result<()> {
        std::fs::File::open(dir)?.sync_all()
    }
    fn exists(&self, path: &Path) -> bool {
        path.exists()
    }
}

/// `inner`, with room for `budget` more bytes of file data.
pub struct ByteBudget<S> {
    inner: S,
    left: Arc<AtomicU64>,
    budget: u64,
}

impl<S: Storage> ByteBudget<S> {
    pub fn new(inner: S, budget: u64) -> Self {
        ByteBudget {
            inner,
            left: Arc::new(AtomicU64::new(budget)),
            budget,
        }
    }
}

struct BudgetFile {
    inner: Box<dyn StorageFile>,
    left: Arc<AtomicU64>,
    budget: u64,
}

impl Write for BudgetFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let left = self.left.load(Ordering::SeqCst);
        if left == 0 && !buf.is_empty() {
            return Err(io::Error::new(
                io::ErrorKind::StorageFull,
                format!(
                    "no space left on device (the test's byte budget of {} bytes is used up)",
                    self.budget
                ),
            ));
        }
        let n = buf.len().min(usize::try_from(left).unwrap_or(usize::MAX));
        let n = self.inner.write(&buf[..n])?;
        self.left.fetch_sub(n as u64, Ordering::SeqCst);
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl StorageFile for BudgetFile {
    fn sync(&mut self) -> io::Result<()> {
        self.inner.sync()
    }
}

impl<S: Storage> Storage for ByteBudget<S> {
    fn create_dir_all(&self, dir: &Path) -> io::Result<()> {
        self.inner.create_dir_all(dir)
    }
    fn create(&self, path: &Path) -> io::Result<Box<dyn StorageFile>> {
        Ok(Box::new(BudgetFile {
            inner: self.inner.create(path)?,
            left: self.left.clone(),
            budget: self.budget,
        }))
    }
    fn rename(&self, from: &Path, to: &Path) -> io::Result<()> {
        self.inner.rename(from, to)
    }
    fn sync_dir(&self, dir: &Path) -> io::Result<()> {
        self.inner.sync_dir(dir)
    }
    fn exists(&self, path: &Path) -> bool {
        self.inner.exists(path)
    }
}

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
enum Entry {
    Dir,
    File(u64),
}

#[derive(Default)]
struct Inode {
    data: Vec<u8>,
    /// Bytes made durable by the last `sync` (files are only appended to).
    synced: usize,
}

#[derive(Default)]
struct MemState {
    next_id: u64,
    inodes: HashMap<u64, Inode>,
    /// Names as a running program sees them.
    live: BTreeMap<PathBuf, Entry>,
    /// Names as they are on the disk.
    durable: BTreeMap<PathBuf, Entry>,
}

/// An in-memory file system that remembers what was made durable; see the module docs.
/// Paths above `root` (given at construction) are taken to exist durably.
#[derive(Clone)]
pub struct PowerCut {
    root: PathBuf,
    state: Arc<Mutex<MemState>>,
}

struct MemFile {
    id: u64,
    state: Arc<Mutex<MemState>>,
}

fn lock(m: &Mutex<MemState>) -> std::sync::MutexGuard<'_, MemState> {
    // A test layer: a panic elsewhere must not hide what was written.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Write for MemFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let mut s = lock(&self.state);
        s.inodes
            .entry(self.id)
            .or_default()
            .data
            .extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl StorageFile for MemFile {
    fn sync(&mut self) -> io::Result<()> {
        let mut s = lock(&self.state);
        let inode = s.inodes.entry(self.id).or_default();
        inode.synced = inode.data.len();
        Ok(())
    }
}

fn not_found(path: &Path, what: &str) -> io::Error {
    io::Error::new(
        io::ErrorKind::NotFound,
        format!("{}: {what}", path.display()),
    )
}

impl PowerCut {
    /// An empty file system for everything under `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        PowerCut {
            root: root.into(),
            state: Arc::default(),
        }
    }

    fn parent_exists(&self, s: &MemState, path: &Path) -> bool {
        match path.parent() {
            Some(p) if p.starts_with(&self.root) && p != self.root => {
                s.live.get(p) == Some(&Entry::Dir)
            }
            _ => true,
        }
    }

    /// Writes what a power cut now would leave under `root` into `out` (same relative paths):
    /// durable names whose directories are durable, each file with its synced bytes.
    pub fn materialize(&self, out: &Path) -> io::Result<()> {
        let s = lock(&self.state);
        std::fs::create_dir_all(out)?;
        let reachable = |p: &Path| {
            p.ancestors()
                .skip(1)
                .take_while(|a| a.starts_with(&self.root) && *a != self.root)
                .all(|a| s.durable.get(a) == Some(&Entry::Dir))
        };
        for (path, entry) in &s.durable {
            let Ok(rel) = path.strip_prefix(&self.root) else {
                continue;
            };
            if !reachable(path) {
                continue;
            }
            let target = out.join(rel);
            match entry {
                Entry::Dir => std::fs::create_dir_all(&target)?,
                Entry::File(id) => {
                    let inode = &s.inodes[id];
                    std::fs::write(&target, &inode.data[..inode.synced])?;
                }
            }
        }
        Ok(())
    }

    /// Bytes written and not yet synced, over every file (to show a cut loses something).
    pub fn unsynced_bytes(&self) -> usize {
        let s = lock(&self.state);
        s.inodes.values().map(|i| i.data.len() - i.synced).sum()
    }
}

impl Storage for PowerCut {
    fn create_dir_all(&self, dir: &Path) -> io::Result<()> {
        let mut s = lock(&self.state);
        let mut missing: Vec<&Path> = dir
            .ancestors()
            .take_while(|a| a.starts_with(&self.root) && *a != self.root)
            .collect();
        missing.reverse();
        for a in missing {
            match s.live.get(a) {
                Some(Entry::Dir) => {}
                Some(Entry::File(_)) => {
                    return Err(io::Error::new(
                        io::ErrorKind::AlreadyExists,
                        format!("{}: a file, not a directory", a.display()),
                    ))
                }
                None => {
                    s.live.insert(a.to_owned(), Entry::Dir);
                }
            }
        }
        Ok(())
    }

    fn create(&self, path: &Path) -> io::Result<Box<dyn StorageFile>> {
        let mut s = lock(&self.state);
        if !self.parent_exists(&s, path) {
            return Err(not_found(path, "no such directory"));
        }
        let id = s.next_id;
        s.next_id += 1;
        s.inodes.insert(id, Inode::default());
        s.live.insert(path.to_owned(), Entry::File(id));
        Ok(Box::new(MemFile {
            id,
            state: self.state.clone(),
        }))
    }

    fn rename(&self, from: &Path, to: &Path) -> io::Result<()> {
        let mut s = lock(&self.state);
        let entry = s
            .live
            .remove(from)
            .ok_or_else(|| not_found(from, "no such file"))?;
        s.live.insert(to.to_owned(), entry);
        Ok(())
    }

    fn sync_dir(&self, dir: &Path) -> io::Result<()> {
        let mut s = lock(&self.state);
        if dir.starts_with(&self.root) && dir != self.root && s.live.get(dir) != Some(&Entry::Dir) {
            return Err(not_found(dir, "no such directory"));
        }
        let in_dir = |p: &Path| p.parent() == Some(dir);
        let live: Vec<(PathBuf, Entry)> = s
            .live
            .iter()
            .filter(|(p, _)| in_dir(p))
            .map(|(p, e)| (p.clone(), *e))
            .collect();
        s.durable.retain(|p, _| !in_dir(p));
        s.durable.extend(live);
        Ok(())
    }

    fn exists(&self, path: &Path) -> bool {
        lock(&self.state).live.contains_key(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(s: &dyn Storage, path: &Path, bytes: &[u8]) -> Box<dyn StorageFile> {
        let mut f = s.create(path).unwrap();
        f.write_all(bytes).unwrap();
        f
    }

    #[test]
    fn a_power_cut_keeps_synced_bytes_under_synced_names_only() {
        let root = Path::new("/virtual");
        let fs = PowerCut::new(root);
        let dir = root.join("seq");
        fs.create_dir_all(&dir.join("clouds")).unwrap();
        // Synced data, name durable after the directory sync.
        let mut a = write(&fs, &dir.join("a.txt"), b"line 1\n");
        a.sync().unwrap();
        a.write_all(b"line 2 not synced").unwrap();
        // Synced data but the directory never synced: the name is lost.
        let mut b = write(&fs, &dir.join("clouds/b.pcd"), b"cloud");
        b.sync().unwrap();
        // Renamed after the directory sync: the old state stays.
        let mut p = write(&fs, &dir.join("p.tmp"), b"counts 1\n");
        p.sync().unwrap();
        fs.rename(&dir.join("p.tmp"), &dir.join("p.txt")).unwrap();
        fs.sync_dir(root).unwrap();
        fs.sync_dir(&dir).unwrap();
        let mut q = write(&fs, &dir.join("p.tmp"), b"counts 2\n");
        q.sync().unwrap();
        fs.rename(&dir.join("p.tmp"), &dir.join("p.txt")).unwrap();
        assert!(fs.unsynced_bytes() > 0);

        let out = tempfile::tempdir().unwrap();
        fs.materialize(out.path()).unwrap();
        let o = out.path().join("seq");
        assert_eq!(std::fs::read(o.join("a.txt")).unwrap(), b"line 1\n");
        assert!(
            o.join("clouds").is_dir(),
            "clouds/ was created before the sync"
        );
        assert!(
            !o.join("clouds/b.pcd").exists(),
            "clouds/ itself never synced"
        );
        assert_eq!(std::fs::read(o.join("p.txt")).unwrap(), b"counts 1\n");
        assert!(!o.join("p.tmp").exists());

        // Sync the directories: everything live becomes durable.
        fs.sync_dir(&dir).unwrap();
        fs.sync_dir(&dir.join("clouds")).unwrap();
        let out = tempfile::tempdir().unwrap();
        fs.materialize(out.path()).unwrap();
        let o = out.path().join("seq");
        assert_eq!(std::fs::read(o.join("clouds/b.pcd")).unwrap(), b"cloud");
        assert_eq!(std::fs::read(o.join("p.txt")).unwrap(), b"counts 2\n");
        assert!(!o.join("p.tmp").exists(), "renamed away, durably");
        assert!(fs.create(&root.join("nodir/x")).is_err());
    }

    #[test]
    fn a_byte_budget_writes_what_fits_then_reports_a_full_disk() {
        let tmp = tempfile::tempdir().unwrap();
        let s = ByteBudget::new(RealStorage, 10);
        let path = tmp.path().join("f.txt");
        let mut f = s.create(&path).unwrap();
        f.write_all(b"12345").unwrap();
        let e = f.write_all(b"6789abcdef").unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::StorageFull);
        assert!(e.to_string().contains("byte budget of 10 bytes"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"123456789a");
        // Another file shares the budget.
        let mut g = s.create(&tmp.path().join("g.txt")).unwrap();
        assert!(g.write_all(b"x").is_err());
        assert!(g.write_all(b"").is_ok());
    }
}
