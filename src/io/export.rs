//! `ejecta export`: snapshots as VTK XML unstructured grids (`.vtu`, one vertex cell per
//! particle, every field as point data, raw appended little-endian binary) plus a `.pvd`
//! collection, so ParaView opens a whole run as a time series.

use crate::io::snapshot::{self, Snapshot, SnapshotError};
use crate::particles::Dtype;
use std::io::Write;
use std::path::{Path, PathBuf};

fn io(path: &Path) -> impl Fn(std::io::Error) -> SnapshotError + '_ {
    move |source| SnapshotError::Io { path: path.to_owned(), source }
}

/// VTK type name of a dtype.
fn vtk_type(d: Dtype) -> &'static str {
    match d {
        Dtype::F32 => "Float32",
        Dtype::U32 => "UInt32",
        Dtype::U8 => "UInt8",
    }
}

/// Writes one snapshot as `.vtu` (through a temporary name).
pub fn write_vtu(s: &Snapshot, path: &Path) -> Result<(), SnapshotError> {
    let n = s.header.n_particles as usize;
    let (x, y, z) = (s.f32("x")?, s.f32("y")?, s.f32("z")?);
    let mut blocks: Vec<(String, Vec<u8>)> = Vec::new();
    let mut arrays = String::new();
    let mut offset = 0usize;
    let mut add = |xml: String, data: Vec<u8>, arrays: &mut String| {
        arrays.push_str(&xml.replace("{OFFSET}", &offset.to_string()));
        offset += 8 + data.len();
        blocks.push((String::new(), data));
    };
    arrays.push_str("      <PointData>\n");
    for c in s.header.columns.iter().filter(|c| !["x", "y", "z"].contains(&c.name.as_str())) {
        let data = s.bytes()[c.offset as usize..(c.offset + c.len_bytes) as usize].to_vec();
        let xml = format!(
            "        <DataArray type=\"{}\" Name=\"{}\" format=\"appended\" offset=\"{{OFFSET}}\"/>\n",
            vtk_type(c.dtype),
            c.name
        );
        add(xml, data, &mut arrays);
    }
    arrays.push_str("      </PointData>\n      <Points>\n");
    let mut pts = Vec::with_capacity(12 * n);
    for k in 0..n {
        for v in [x[k], y[k], z[k]] {
            pts.extend_from_slice(&v.to_le_bytes());
        }
    }
    add(
        "        <DataArray type=\"Float32\" Name=\"position\" NumberOfComponents=\"3\" format=\"appended\" offset=\"{OFFSET}\"/>\n".into(),
        pts,
        &mut arrays,
    );
    arrays.push_str("      </Points>\n      <Cells>\n");
    let conn: Vec<u8> = (0..n as i32).flat_map(|k| k.to_le_bytes()).collect();
    let offs: Vec<u8> = (1..=n as i32).flat_map(|k| k.to_le_bytes()).collect();
    add(
        "        <DataArray type=\"Int32\" Name=\"connectivity\" format=\"appended\" offset=\"{OFFSET}\"/>\n".into(),
        conn,
        &mut arrays,
    );
    add(
        "        <DataArray type=\"Int32\" Name=\"offsets\" format=\"appended\" offset=\"{OFFSET}\"/>\n".into(),
        offs,
        &mut arrays,
    );
    // VTK_VERTEX = 1
    add(
        "        <DataArray type=\"UInt8\" Name=\"types\" format=\"appended\" offset=\"{OFFSET}\"/>\n".into(),
        vec![1u8; n],
        &mut arrays,
    );
    arrays.push_str("      </Cells>\n");
    let tmp = path.with_extension("vtu.tmp");
    let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp).map_err(io(&tmp))?);
    let head = format!(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  <UnstructuredGrid>\n    <FieldData>\n      <DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{:e}</DataArray>\n    </FieldData>\n    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n{arrays}    </Piece>\n  </UnstructuredGrid>\n  <AppendedData encoding=\"raw\">\n_",
        s.header.time_s
    );
    w.write_all(head.as_bytes()).map_err(io(&tmp))?;
    for (_, data) in &blocks {
        w.write_all(&(data.len() as u64).to_le_bytes()).map_err(io(&tmp))?;
        w.write_all(data).map_err(io(&tmp))?;
    }
    w.write_all(b"\n  </AppendedData>\n</VTKFile>\n").map_err(io(&tmp))?;
    w.flush().map_err(io(&tmp))?;
    drop(w);
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Exports the snapshots of `run` (all, or those at `t_us`, within 1 ns) to `RUN/vtk/`;
/// returns the `.pvd` path.
pub fn export_vtk(run: &Path, t_us: &[f64]) -> Result<PathBuf, SnapshotError> {
    let (snaps, damaged) = snapshot::open_all(run)?;
    if t_us.is_empty()
        && let Some((path, why)) = damaged.first()
    {
        return Err(SnapshotError::Format {
            path: path.clone(),
            problem: format!("cannot export every snapshot ({why}); give --t-us for the others"),
        });
    }
    let times: Vec<f64> = snaps.iter().map(|(_, s)| s.header.time_s * 1e6).collect();
    for &want in t_us {
        if !times.iter().any(|&t| (want - t).abs() < 1e-3) {
            let problem = snapshot::no_snapshot_at(want, &times, &damaged);
            return Err(SnapshotError::Field { path: run.join("snapshots"), problem });
        }
    }
    let chosen: Vec<(usize, Snapshot)> = snaps
        .into_iter()
        .filter(|(_, s)| t_us.is_empty() || t_us.iter().any(|&want| (want - s.header.time_s * 1e6).abs() < 1e-3))
        .collect();
    let dir = run.join("vtk");
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let mut pvd = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (k, s) in &chosen {
        let name = format!("snap_{k:05}.vtu");
        write_vtu(s, &dir.join(&name))?;
        pvd.push_str(&format!("    <DataSet timestep=\"{:e}\" part=\"0\" file=\"{name}\"/>\n", s.header.time_s * 1e6));
    }
    pvd.push_str("  </Collection>\n</VTKFile>\n");
    let path = dir.join("run.pvd");
    std::fs::write(&path, pvd).map_err(io(&path))?;
    Ok(path)
}
