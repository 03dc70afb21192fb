//! What is plugged in, and whether this user may open it: a sysfs scan of
//! `/sys/bus/usb/devices` (no libusb needed) plus a permission check on the device nodes.
//! Behind `maploc devices`. Roots are injectable so tests build a fake tree.

use std::fmt::Write as _;
use std::fs;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use crate::phidget::protocol::{FirmwareVersion, PHIDGETS_VID, SPATIAL_PID};

pub use crate::xtion_config::{XTION_PIDS, XTION_VID};

/// The group our udev rules give read/write access.
pub const ACCESS_GROUP: &str = "plugdev";

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum DeviceKind {
    Xtion,
    PhidgetSpatial,
}

impl DeviceKind {
    pub fn classify(vid: u16, pid: u16) -> Option<Self> {
        match (vid, pid) {
            (XTION_VID, p) if XTION_PIDS.contains(&p) => Some(DeviceKind::Xtion),
            (PHIDGETS_VID, SPATIAL_PID) => Some(DeviceKind::PhidgetSpatial),
            _ => None,
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            DeviceKind::Xtion => "ASUS Xtion (PS1080)",
            DeviceKind::PhidgetSpatial => "PhidgetSpatial 3/3/3",
        }
    }

    /// The udev rule file in this repository's `systemd/` directory.
    pub fn rule_file(self) -> &'static str {
        match self {
            DeviceKind::Xtion => "systemd/70-maploc-xtion.rules",
            DeviceKind::PhidgetSpatial => "systemd/70-maploc-phidgetspatial.rules",
        }
    }
}

/// Where to look (the real system: `/sys`, `/dev`, `/etc/group`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScanRoots {
    pub sysfs: PathBuf,
    pub dev: PathBuf,
    pub group_file: PathBuf,
}

impl Default for ScanRoots {
    fn default() -> Self {
        ScanRoots {
            sysfs: PathBuf::from("/sys"),
            dev: PathBuf::from("/dev"),
            group_file: PathBuf::from("/etc/group"),
        }
    }
}

/// The user whose access is checked.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UserIdentity {
    pub uid: u32,
    /// Effective gid and supplementary groups.
    pub gids: Vec<u32>,
}

impl UserIdentity {
    /// The effective ids of this process, from `/proc/self/status`.
    pub fn current() -> Result<Self, String> {
        let text = fs::read_to_string("/proc/self/status")
            .map_err(|e| format!("cannot read /proc/self/status: {e}"))?;
        UserIdentity::from_proc_status(&text)
            .ok_or_else(|| "no Uid:/Gid: lines in /proc/self/status".to_string())
    }

    pub fn from_proc_status(text: &str) -> Option<Self> {
        let field = |name: &str| {
            text.lines().find_map(|l| l.strip_prefix(name)).map(|rest| {
                rest.split_whitespace()
                    .filter_map(|v| v.parse::<u32>().ok())
                    .collect::<Vec<_>>()
            })
        };
        let uid = *field("Uid:")?.get(1)?;
        let mut gids = vec![*field("Gid:")?.get(1)?];
        gids.extend(field("Groups:").unwrap_or_default());
        Some(UserIdentity { uid, gids })
    }
}

/// Group name -> gid and back, from an `/etc/group` file.
#[derive(Clone, Debug, Default)]
pub struct Groups(Vec<(String, u32)>);

impl Groups {
    pub fn load(path: &Path) -> Self {
        let text = fs::read_to_string(path).unwrap_or_default();
        Groups(
            text.lines()
                .filter_map(|l| {
                    let mut f = l.split(':');
                    let name = f.next()?.to_string();
                    let gid = f.nth(1)?.parse().ok()?;
                    Some((name, gid))
                })
                .collect(),
        )
    }

    pub fn name(&self, gid: u32) -> Option<&str> {
        self.0
            .iter()
            .find(|(_, g)| *g == gid)
            .map(|(n, _)| n.as_str())
    }

    pub fn gid(&self, name: &str) -> Option<u32> {
        self.0.iter().find(|(n, _)| n == name).map(|(_, g)| *g)
    }
}

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Access {
    ReadWrite,
    Denied { mode: u32, uid: u32, gid: u32 },
    Missing,
}

/// Read and write permission as the kernel checks it (owner, else group, else other; root
/// always). ACLs (udev `uaccess`) are not evaluated: a seat ACL can grant more.
pub fn can_read_write(mode: u32, owner: u32, group: u32, user: &UserIdentity) -> bool {
    if user.uid == 0 {
        return true;
    }
    let bits = if user.uid == owner {
        (mode >> 6) & 0o7
    } else if user.gids.contains(&group) {
        (mode >> 3) & 0o7
    } else {
        mode & 0o7
    };
    bits & 0o6 == 0o6
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeCheck {
    pub path: PathBuf,
    pub access: Access,
}

fn check_node(path: PathBuf, user: &UserIdentity) -> NodeCheck {
    let access = match fs::metadata(&path) {
        Err(_) => Access::Missing,
        Ok(m) if can_read_write(m.mode(), m.uid(), m.gid(), user) => Access::ReadWrite,
        Ok(m) => Access::Denied {
            mode: m.mode() & 0o7777,
            uid: m.uid(),
            gid: m.gid(),
        },
    };
    NodeCheck { path, access }
}

/// One unit found in sysfs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UsbUnit {
    pub kind: DeviceKind,
    /// The sysfs name, e.g. `1-1.2` (bus 1, port path 1.2).
    pub sysfs_name: String,
    pub vid: u16,
    pub pid: u16,
    pub bus: u16,
    pub address: u16,
    pub serial: Option<String>,
    pub bcd_device: Option<u16>,
    pub product: Option<String>,
    /// `/dev/bus/usb/BBB/DDD`: what libusb (and OpenNI2's PS1080 driver) opens.
    pub usb_node: NodeCheck,
    /// `/dev/hidrawN` nodes of its HID interfaces: what hidapi opens.
    pub hidraw: Vec<NodeCheck>,
}

impl UsbUnit {
    /// The node this program needs: the hidraw node for the Phidget, the USB node otherwise.
    pub fn needed_nodes(&self) -> Vec<&NodeCheck> {
        match self.kind {
            DeviceKind::Xtion => vec![&self.usb_node],
            DeviceKind::PhidgetSpatial if self.hidraw.is_empty() => vec![&self.usb_node],
            DeviceKind::PhidgetSpatial => self.hidraw.iter().collect(),
        }
    }

    pub fn can_open(&self) -> bool {
        let nodes = self.needed_nodes();
        !self.hidraw_missing() && nodes.iter().all(|n| n.access == Access::ReadWrite)
    }

    /// A Phidget without a hidraw node: usbhid is not bound (or another program detached it).
    pub fn hidraw_missing(&self) -> bool {
        self.kind == DeviceKind::PhidgetSpatial && self.hidraw.is_empty()
    }

    pub fn firmware(&self) -> Option<String> {
        let bcd = self.bcd_device?;
        Some(match self.kind {
            DeviceKind::PhidgetSpatial => {
                let v = FirmwareVersion::from_bcd_device(bcd);
                format!("{v} ({})", v.product())
            }
            DeviceKind::Xtion => format!("{:x}.{:02x}", bcd >> 8, bcd & 0xff),
        })
    }
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ScanOutcome {
    /// No `<sysfs>/bus/usb/devices`: no USB subsystem (containers, CI).
    NoUsbSubsystem(PathBuf),
    Units(Vec<UsbUnit>),
}

fn read_trim(p: &Path) -> Option<String> {
    fs::read_to_string(p)
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
}

fn read_hex(p: &Path) -> Option<u16> {
    u16::from_str_radix(&read_trim(p)?, 16).ok()
}

fn read_dec(p: &Path) -> Option<u16> {
    read_trim(p)?.parse().ok()
}

/// `<intf>/<hid device>/hidraw/hidrawN` under each interface directory of the device.
fn hidraw_nodes(
    dev_dir: &Path,
    name: &str,
    roots: &ScanRoots,
    user: &UserIdentity,
) -> Vec<NodeCheck> {
    let mut out = Vec::new();
    let prefix = format!("{name}:");
    let Ok(intfs) = fs::read_dir(dev_dir) else {
        return out;
    };
    let mut intfs: Vec<PathBuf> = intfs
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    intfs.sort();
    for intf in intfs {
        let Ok(hids) = fs::read_dir(&intf) else {
            continue;
        };
        for hid in hids.flatten() {
            let Ok(raws) = fs::read_dir(hid.path().join("hidraw")) else {
                continue;
            };
            let mut names: Vec<String> = raws
                .flatten()
                .map(|r| r.file_name().to_string_lossy().into_owned())
                .collect();
            names.sort();
            out.extend(
                names
                    .into_iter()
                    .map(|n| check_node(roots.dev.join(n), user)),
            );
        }
    }
    out
}

/// Lists the Xtion and PhidgetSpatial units under `<sysfs>/bus/usb/devices`.
pub fn scan(roots: &ScanRoots, user: &UserIdentity) -> ScanOutcome {
    let base = roots.sysfs.join("bus/usb/devices");
    let Ok(entries) = fs::read_dir(&base) else {
        return ScanOutcome::NoUsbSubsystem(base);
    };
    let mut units = Vec::new();
    let mut names: Vec<String> = entries
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    for name in names.into_iter().filter(|n| !n.contains(':')) {
        let d = base.join(&name);
        let (Some(vid), Some(pid)) = (
            read_hex(&d.join("idVendor")),
            read_hex(&d.join("idProduct")),
        ) else {
            continue;
        };
        let Some(kind) = DeviceKind::classify(vid, pid) else {
            continue;
        };
        let bus = read_dec(&d.join("busnum")).unwrap_or(0);
        let address = read_dec(&d.join("devnum")).unwrap_or(0);
        units.push(UsbUnit {
            kind,
            vid,
            pid,
            bus,
            address,
            serial: read_trim(&d.join("serial")),
            bcd_device: read_hex(&d.join("bcdDevice")),
            product: read_trim(&d.join("product")),
            usb_node: check_node(
                roots.dev.join(format!("bus/usb/{bus:03}/{address:03}")),
                user,
            ),
            hidraw: if kind == DeviceKind::PhidgetSpatial {
                hidraw_nodes(&d, &name, roots, user)
            } else {
                Vec::new()
            },
            sysfs_name: name,
        });
    }
    ScanOutcome::Units(units)
}

/// The exact fix for a unit this user cannot open, or `None` when it can.
pub fn fix_text(unit: &UsbUnit, user: &UserIdentity, groups: &Groups) -> Option<String> {
    if unit.hidraw_missing() {
        return Some(format!(
            "no hidraw node: the kernel's usbhid driver is not bound to {:04x}:{:04x}. Stop any libphidget \
             program (Phidget control panel, phidget22 network server, ROS phidgets driver), which detaches \
             it, then unplug and re-plug the board; do not blacklist usbhid.",
            unit.vid, unit.pid
        ));
    }
    if unit.can_open() {
        return None;
    }
    let nodes = unit.needed_nodes();
    if let Some(n) = nodes.iter().find(|n| n.access == Access::Missing) {
        return Some(format!(
            "device node {} is missing: udev (or devtmpfs) has not created it; on a container, pass the device through",
            n.path.display()
        ));
    }
    let plugdev = groups.gid(ACCESS_GROUP);
    let in_group = plugdev.is_some_and(|g| user.gids.contains(&g));
    // The rules are in effect when a node is group-plugdev with group read/write.
    let rules_active = nodes.iter().all(|n| match n.access {
        Access::Denied { mode, gid, .. } => Some(gid) == plugdev && mode & 0o060 == 0o060,
        _ => true,
    });
    let vendor = format!("{:04x}", unit.vid);
    let mut s = String::new();
    let denied: Vec<String> = nodes
        .iter()
        .filter_map(|n| match n.access {
            Access::Denied { mode, uid, gid } => Some(format!(
                "{} is mode {mode:04o}, owner {uid}, group {}",
                n.path.display(),
                groups
                    .name(gid)
                    .map_or_else(|| gid.to_string(), str::to_string)
            )),
            _ => None,
        })
        .collect();
    let _ = writeln!(s, "this user cannot open it: {}", denied.join("; "));
    if !rules_active {
        let _ = writeln!(s, "  install the udev rule (from the maploc source tree):");
        let _ = writeln!(
            s,
            "    sudo install -m 0644 {} /etc/udev/rules.d/",
            unit.kind.rule_file()
        );
        let _ = writeln!(
            s,
            "    sudo udevadm control --reload-rules && sudo udevadm trigger --attr-match=idVendor={vendor}"
        );
    }
    if !in_group {
        let _ = writeln!(
            s,
            "  add this user to group {ACCESS_GROUP}, then log out and in:"
        );
        let _ = writeln!(s, "    sudo usermod -aG {ACCESS_GROUP} $USER");
    }
    if rules_active && in_group {
        let _ = writeln!(s, "  the rule is active and this user is in {ACCESS_GROUP}: log out and in (group membership is read at login)");
    }
    Some(s.trim_end().to_string())
}

/// The full `maploc devices` report.
pub fn render(outcome: &ScanOutcome, user: &UserIdentity, groups: &Groups) -> String {
    let nothing = format!(
        "Looked for ASUS Xtion ({XTION_VID:04x}:{:04x}, {XTION_VID:04x}:{:04x}) and PhidgetSpatial \
         ({PHIDGETS_VID:04x}:{SPATIAL_PID:04x}).",
        XTION_PIDS[0], XTION_PIDS[1]
    );
    let units = match outcome {
        ScanOutcome::NoUsbSubsystem(p) => {
            return format!(
                "No USB devices: {} does not exist (no USB subsystem here, e.g. a container or CI machine).\n{nothing}\n",
                p.display()
            )
        }
        ScanOutcome::Units(u) if u.is_empty() => {
            return format!(
                "No Xtion or PhidgetSpatial is plugged in.\n{nothing}\nPlug them in (the Xtion on a USB 2 port) and run `maploc devices` again.\n"
            )
        }
        ScanOutcome::Units(u) => u,
    };
    let mut s = String::new();
    for u in units {
        let _ = writeln!(
            s,
            "{} {:04x}:{:04x} at bus {:03} address {:03} (sysfs {})",
            u.kind.label(),
            u.vid,
            u.pid,
            u.bus,
            u.address,
            u.sysfs_name
        );
        if let Some(p) = &u.product {
            let _ = writeln!(s, "  product:  {p}");
        }
        let _ = writeln!(
            s,
            "  serial:   {}",
            u.serial.as_deref().unwrap_or("(not readable)")
        );
        let _ = writeln!(
            s,
            "  firmware: {}",
            u.firmware()
                .unwrap_or_else(|| "(bcdDevice not readable)".into())
        );
        let nodes: Vec<String> = u
            .needed_nodes()
            .iter()
            .map(|n| n.path.display().to_string())
            .collect();
        match fix_text(u, user, groups) {
            None => {
                let _ = writeln!(s, "  access:   ok ({} read/write)", nodes.join(", "));
            }
            Some(fix) => {
                let _ = writeln!(s, "  access:   NO ({})", nodes.join(", "));
                for l in fix.lines() {
                    let _ = writeln!(s, "  {l}");
                }
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn permission_bits_as_the_kernel_checks_them() {
        let u = UserIdentity {
            uid: 1000,
            gids: vec![1000, 46],
        };
        assert!(can_read_write(0o660, 0, 46, &u), "group rw");
        assert!(!can_read_write(0o640, 0, 46, &u), "group read only");
        assert!(!can_read_write(0o660, 0, 44, &u), "other group");
        assert!(can_read_write(0o666, 0, 44, &u), "world rw");
        assert!(
            !can_read_write(0o066, 1000, 46, &u),
            "owner bits win even when group allows"
        );
        let root = UserIdentity {
            uid: 0,
            gids: vec![0],
        };
        assert!(can_read_write(0o000, 5, 5, &root));
    }

    #[test]
    fn proc_status_gives_effective_ids_and_groups() {
        let t =
            "Name:\tx\nUid:\t1000\t1001\t1000\t1000\nGid:\t100\t101\t100\t100\nGroups:\t46 44 \n";
        assert_eq!(
            UserIdentity::from_proc_status(t),
            Some(UserIdentity {
                uid: 1001,
                gids: vec![101, 46, 44]
            })
        );
        assert_eq!(UserIdentity::from_proc_status("Name: x"), None);
    }

    struct Fake {
        dir: tempfile::TempDir,
        roots: ScanRoots,
        me_gid: u32,
    }

    fn fake() -> Fake {
        let dir = tempfile::tempdir().unwrap();
        let roots = ScanRoots {
            sysfs: dir.path().join("sys"),
            dev: dir.path().join("dev"),
            group_file: dir.path().join("group"),
        };
        fs::create_dir_all(roots.sysfs.join("bus/usb/devices")).unwrap();
        fs::create_dir_all(roots.dev.join("bus/usb")).unwrap();
        let me_gid = fs::metadata(dir.path()).unwrap().gid();
        // plugdev is the tree owner's group, so chmod alone decides group access.
        fs::write(
            &roots.group_file,
            format!("root:x:0:\nvideo:x:44:\n{ACCESS_GROUP}:x:{me_gid}:\n"),
        )
        .unwrap();
        Fake { dir, roots, me_gid }
    }

    fn add_device(
        f: &Fake,
        name: &str,
        (vid, pid): (&str, &str),
        (bus, dev): (u16, u16),
        serial: Option<&str>,
        bcd: &str,
        mode: u32,
    ) {
        let d = f.roots.sysfs.join("bus/usb/devices").join(name);
        fs::create_dir_all(&d).unwrap();
        for (k, v) in [("idVendor", vid), ("idProduct", pid), ("bcdDevice", bcd)] {
            fs::write(d.join(k), format!("{v}\n")).unwrap();
        }
        fs::write(d.join("busnum"), format!("{bus}\n")).unwrap();
        fs::write(d.join("devnum"), format!("{dev}\n")).unwrap();
        if let Some(s) = serial {
            fs::write(d.join("serial"), format!("{s}\n")).unwrap();
        }
        let node_dir = f.roots.dev.join(format!("bus/usb/{bus:03}"));
        fs::create_dir_all(&node_dir).unwrap();
        let node = node_dir.join(format!("{dev:03}"));
        fs::write(&node, "").unwrap();
        fs::set_permissions(&node, fs::Permissions::from_mode(mode)).unwrap();
    }

    fn add_hidraw(f: &Fake, name: &str, raw: &str, mode: u32) {
        let h = f
            .roots
            .sysfs
            .join("bus/usb/devices")
            .join(name)
            .join(format!("{name}:1.0/0003:06C2:0033.0001/hidraw/{raw}"));
        fs::create_dir_all(h).unwrap();
        let node = f.roots.dev.join(raw);
        fs::write(&node, "").unwrap();
        fs::set_permissions(&node, fs::Permissions::from_mode(mode)).unwrap();
    }

    /// A user who owns nothing in the tree: not the owner, maybe in the tree's group.
    fn user(f: &Fake, in_plugdev: bool) -> UserIdentity {
        let other = f.me_gid.wrapping_add(12345);
        UserIdentity {
            uid: 4242,
            gids: if in_plugdev {
                vec![other, f.me_gid]
            } else {
                vec![other]
            },
        }
    }

    /// The fix text `maploc devices` prints for the first unit found under `f`.
    fn first_unit_fix(f: &Fake, u: &UserIdentity) -> String {
        let g = Groups::load(&f.roots.group_file);
        let ScanOutcome::Units(units) = scan(&f.roots, u) else {
            panic!("expected a unit in the fake sysfs tree")
        };
        fix_text(&units[0], u, &g).expect("a fix for this unit")
    }

    #[test]
    fn no_usb_subsystem_and_nothing_plugged_in_say_so_plainly() {
        let f = fake();
        let u = user(&f, true);
        let g = Groups::load(&f.roots.group_file);
        let text = render(&scan(&f.roots, &u), &u, &g);
        assert!(
            text.starts_with("No Xtion or PhidgetSpatial is plugged in."),
            "{text}"
        );
        assert!(
            text.contains("1d27:0600") && text.contains("1d27:0601") && text.contains("06c2:0033")
        );

        let missing = ScanRoots {
            sysfs: f.dir.path().join("nosys"),
            ..f.roots.clone()
        };
        let text = render(&scan(&missing, &u), &u, &g);
        assert!(
            text.contains("No USB devices")
                && text.contains("nosys/bus/usb/devices does not exist"),
            "{text}"
        );
    }

    #[test]
    fn units_are_listed_with_bus_address_serial_firmware_and_access() {
        let f = fake();
        add_device(&f, "1-1", ("1d27", "0601"), (1, 5), None, "0108", 0o666);
        add_device(
            &f,
            "1-2",
            ("06c2", "0033"),
            (1, 7),
            Some("301234"),
            "0402",
            0o600,
        );
        add_hidraw(&f, "1-2", "hidraw3", 0o660);
        add_device(
            &f,
            "2-1",
            ("046d", "c52b"),
            (2, 2),
            Some("x"),
            "1201",
            0o666,
        ); // a mouse: ignored
        let u = user(&f, true);
        let g = Groups::load(&f.roots.group_file);
        let ScanOutcome::Units(units) = scan(&f.roots, &u) else {
            panic!()
        };
        assert_eq!(units.len(), 2);
        assert_eq!(
            (units[0].kind, units[0].bus, units[0].address),
            (DeviceKind::Xtion, 1, 5)
        );
        assert_eq!(units[1].serial.as_deref(), Some("301234"));
        assert_eq!(units[1].hidraw[0].path, f.roots.dev.join("hidraw3"));
        assert!(
            units.iter().all(UsbUnit::can_open),
            "xtion 0666; phidget via hidraw 0660 + group"
        );
        let text = render(&ScanOutcome::Units(units), &u, &g);
        assert!(
            text.contains("ASUS Xtion (PS1080) 1d27:0601 at bus 001 address 005"),
            "{text}"
        );
        assert!(text.contains("serial:   (not readable)"));
        assert!(text.contains("firmware: 1.08"));
        assert!(
            text.contains("firmware: 402 (1044_0 PhidgetSpatial Precision 3/3/3)"),
            "{text}"
        );
        assert!(text.contains("serial:   301234"));
        assert!(!text.contains("NO ("), "{text}");
    }

    #[test]
    fn no_rule_installed_gives_the_rule_file_and_the_group_fix() {
        let f = fake();
        add_device(
            &f,
            "3-4",
            ("1d27", "0600"),
            (3, 9),
            Some("A1"),
            "0001",
            0o600,
        );
        let u = user(&f, false);
        let g = Groups::load(&f.roots.group_file);
        let ScanOutcome::Units(units) = scan(&f.roots, &u) else {
            panic!()
        };
        let fix = fix_text(&units[0], &u, &g).unwrap();
        assert!(
            fix.contains(&format!(
                "{} is mode 0600",
                f.roots.dev.join("bus/usb/003/009").display()
            )),
            "{fix}"
        );
        assert!(
            fix.contains("sudo install -m 0644 systemd/70-maploc-xtion.rules /etc/udev/rules.d/"),
            "{fix}"
        );
        assert!(fix.contains("--attr-match=idVendor=1d27"), "{fix}");
        assert!(fix.contains("sudo usermod -aG plugdev $USER"), "{fix}");
        let text = render(&ScanOutcome::Units(units), &u, &g);
        assert!(text.contains("access:   NO ("), "{text}");
    }

    #[test]
    fn rule_active_but_user_not_in_group_gives_only_the_group_fix() {
        let f = fake();
        add_device(
            &f,
            "1-2",
            ("06c2", "0033"),
            (1, 7),
            Some("301234"),
            "0402",
            0o660,
        );
        add_hidraw(&f, "1-2", "hidraw0", 0o660);
        let u = user(&f, false);
        let fix = first_unit_fix(&f, &u);
        assert!(
            fix.contains("hidraw0 is mode 0660") && fix.contains("group plugdev"),
            "{fix}"
        );
        assert!(!fix.contains("udevadm"), "{fix}");
        assert!(fix.contains("usermod -aG plugdev"), "{fix}");
        // In the group now, but the hidraw node alone is 0600 (the USB-only rule did not reach it).
        let f2 = fake();
        add_device(&f2, "1-2", ("06c2", "0033"), (1, 7), None, "0505", 0o660);
        add_hidraw(&f2, "1-2", "hidraw1", 0o600);
        let u2 = user(&f2, true);
        let fix = first_unit_fix(&f2, &u2);
        assert!(
            fix.contains("systemd/70-maploc-phidgetspatial.rules") && !fix.contains("usermod"),
            "{fix}"
        );
    }

    #[test]
    fn a_phidget_without_hidraw_or_a_missing_node_is_explained() {
        let f = fake();
        add_device(&f, "1-2", ("06c2", "0033"), (1, 7), None, "0402", 0o666);
        let u = user(&f, true);
        let fix = first_unit_fix(&f, &u);
        assert!(
            fix.contains("no hidraw node") && fix.contains("usbhid") && fix.contains("06c2:0033"),
            "{fix}"
        );

        let f = fake();
        add_device(&f, "1-1", ("1d27", "0600"), (1, 5), None, "0001", 0o666);
        fs::remove_file(f.roots.dev.join("bus/usb/001/005")).unwrap();
        let fix = first_unit_fix(&f, &u);
        assert!(fix.contains("bus/usb/001/005 is missing"), "{fix}");
    }
}
