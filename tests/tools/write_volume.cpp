// tessera_write_volume: copies a raw volume into another volume format, value for value, so that
// the end-to-end tests can check that every reader renders the same image.
//
//   tessera_write_volume IN_RAW DIMX DIMY DIMZ TYPE OUT [--spacing=SX,SY,SZ | --no-spacing]
//
// IN_RAW holds DIMX x DIMY x DIMZ voxels, x fastest, little endian, of TYPE uint8, uint16 or
// float32. OUT's name picks the format:
//   .gz.nrrd  attached NRRD, gzip encoding     .nrrd  attached NRRD, raw encoding
//   .nhdr     detached NRRD header + OUT with .raw in place of .nhdr (raw encoding)
//   .nii      NIfTI-1, single file             .nii.gz  the same, gzip-compressed
//   .h5       HDF5 dataset "/volume" [DIMZ][DIMY][DIMX] with attribute "spacing" (x, y, z)
// Spacing is 1,1,1 unless --spacing says otherwise; NIfTI-1 stores it as float32, so use values
// a float holds exactly (1, 0.5, 1.25) where renders of every copy must match. Exits 2 with a
// message on bad arguments or I/O errors. Little-endian hosts only (the files say "little").

#include <hdf5.h>
#include <nifti1.h>
#include <zlib.h>

#include <array>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <vector>

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
              "tessera_write_volume writes little-endian files");

namespace {

struct Volume {
    std::array<std::int64_t, 3> dims{};
    std::array<double, 3> spacing{1, 1, 1};
    bool write_spacing = true;  // --no-spacing: an HDF5 dataset without the attribute
    std::string type;  // uint8, uint16, float32
    std::vector<char> voxels;
};

[[noreturn]] void fail(const std::string& message) { throw std::runtime_error(message); }

bool ends_with(const std::string& s, const std::string& suffix) {
    return s.size() >= suffix.size() &&
           s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::size_t type_size(const std::string& type) {
    if (type == "uint8") return 1;
    if (type == "uint16") return 2;
    if (type == "float32") return 4;
    fail("TYPE = " + type + "; expected uint8, uint16 or float32");
}

std::vector<char> read_file(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) fail(path + ": cannot open");
    return std::vector<char>(std::istreambuf_iterator<char>(in), {});
}

void write_file(const std::string& path, const std::string& head, const std::vector<char>& body) {
    std::ofstream out(path, std::ios::binary);
    out.write(head.data(), static_cast<std::streamsize>(head.size()));
    out.write(body.data(), static_cast<std::streamsize>(body.size()));
    if (!out) fail(path + ": cannot write");
}

// A gzip stream (RFC 1952) of `data`.
std::vector<char> gzip(const std::vector<char>& data) {
    z_stream z{};
    if (deflateInit2(&z, Z_DEFAULT_COMPRESSION, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) !=
        Z_OK) {
        fail("deflateInit2 failed");
    }
    std::vector<char> out(deflateBound(&z, data.size()));
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
    z.avail_in = static_cast<uInt>(data.size());
    z.next_out = reinterpret_cast<Bytef*>(out.data());
    z.avail_out = static_cast<uInt>(out.size());
    if (deflate(&z, Z_FINISH) != Z_STREAM_END) fail("deflate failed");
    out.resize(z.total_out);
    deflateEnd(&z);
    return out;
}

std::string nrrd_header(const Volume& v, const std::string& encoding,
                        const std::string& data_file) {
    const char* type = v.type == "uint8" ? "uint8" : v.type == "uint16" ? "uint16" : "float";
    char spacings[128];
    std::snprintf(spacings, sizeof spacings, "%.17g %.17g %.17g", v.spacing[0], v.spacing[1],
                  v.spacing[2]);
    std::string h = "NRRD0004\n# written by tessera_write_volume\n";
    h += std::string("type: ") + type + "\ndimension: 3\n";
    h += "sizes: " + std::to_string(v.dims[0]) + " " + std::to_string(v.dims[1]) + " " +
         std::to_string(v.dims[2]) + "\n";
    h += std::string("spacings: ") + spacings + "\nendian: little\nencoding: " + encoding + "\n";
    if (!data_file.empty()) h += "data file: " + data_file + "\n";
    return h + "\n";
}

std::string nifti_header(const Volume& v) {
    nifti_1_header h{};
    h.sizeof_hdr = 348;
    h.dim[0] = 3;
    for (int a = 0; a < 3; ++a) {
        if (v.dims[static_cast<size_t>(a)] > 32767) fail("NIfTI-1 dims are at most 32767");
        h.dim[a + 1] = static_cast<short>(v.dims[static_cast<size_t>(a)]);
        h.pixdim[a + 1] = static_cast<float>(v.spacing[static_cast<size_t>(a)]);
    }
    for (int a = 4; a < 8; ++a) h.dim[a] = 1;
    h.pixdim[0] = 1;
    h.datatype = v.type == "uint8" ? DT_UINT8 : v.type == "uint16" ? DT_UINT16 : DT_FLOAT32;
    h.bitpix = static_cast<short>(8 * type_size(v.type));
    h.vox_offset = 352;
    h.scl_slope = 1;  // (1, 0): stored values as they are
    h.xyzt_units = NIFTI_UNITS_MM;
    h.sform_code = NIFTI_XFORM_SCANNER_ANAT;
    h.srow_x[0] = h.pixdim[1];
    h.srow_y[1] = h.pixdim[2];
    h.srow_z[2] = h.pixdim[3];
    std::memcpy(h.magic, "n+1", 4);
    std::string bytes(reinterpret_cast<const char*>(&h), sizeof h);
    return bytes + std::string(4, '\0');  // no extensions
}

void check(herr_t status, const std::string& what) {
    if (status < 0) fail("HDF5: " + what + " failed");
}

void write_hdf5(const std::string& path, const Volume& v) {
    hid_t mem = v.type == "uint8"    ? H5T_NATIVE_UINT8
                : v.type == "uint16" ? H5T_NATIVE_UINT16
                                     : H5T_NATIVE_FLOAT;
    hid_t file = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    if (file < 0) fail(path + ": cannot create");
    const hsize_t shape[3] = {static_cast<hsize_t>(v.dims[2]), static_cast<hsize_t>(v.dims[1]),
                              static_cast<hsize_t>(v.dims[0])};
    hid_t space = H5Screate_simple(3, shape, nullptr);
    hid_t dset = H5Dcreate2(file, "/volume", mem, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    if (dset < 0) fail(path + ": cannot create dataset /volume");
    check(H5Dwrite(dset, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.voxels.data()), "H5Dwrite");
    if (v.write_spacing) {
        const hsize_t three = 3;
        hid_t attr_space = H5Screate_simple(1, &three, nullptr);
        hid_t attr =
            H5Acreate2(dset, "spacing", H5T_NATIVE_DOUBLE, attr_space, H5P_DEFAULT, H5P_DEFAULT);
        check(H5Awrite(attr, H5T_NATIVE_DOUBLE, v.spacing.data()), "H5Awrite");
        H5Aclose(attr);
        H5Sclose(attr_space);
    }
    H5Dclose(dset);
    H5Sclose(space);
    // Two datasets that a reader must refuse, for the bad-file tests: "/plane" (2D, the first
    // z-slice) and "/int64" (3D, 64-bit integers, all zero).
    const hsize_t plane_shape[2] = {shape[1], shape[2]};
    hid_t plane_space = H5Screate_simple(2, plane_shape, nullptr);
    hid_t plane =
        H5Dcreate2(file, "/plane", mem, plane_space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    check(H5Dwrite(plane, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.voxels.data()), "H5Dwrite /plane");
    H5Dclose(plane);
    H5Sclose(plane_space);
    std::vector<std::int64_t> zeros(static_cast<size_t>(shape[0] * shape[1] * shape[2]), 0);
    hid_t wide_space = H5Screate_simple(3, shape, nullptr);
    hid_t wide = H5Dcreate2(file, "/int64", H5T_NATIVE_INT64, wide_space, H5P_DEFAULT, H5P_DEFAULT,
                            H5P_DEFAULT);
    check(H5Dwrite(wide, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, zeros.data()),
          "H5Dwrite /int64");
    H5Dclose(wide);
    H5Sclose(wide_space);
    check(H5Fclose(file), "H5Fclose");
}

void write_volume(const std::string& out, const Volume& v) {
    if (ends_with(out, ".gz.nrrd")) {
        write_file(out, nrrd_header(v, "gzip", ""), gzip(v.voxels));
    } else if (ends_with(out, ".nrrd")) {
        write_file(out, nrrd_header(v, "raw", ""), v.voxels);
    } else if (ends_with(out, ".nhdr")) {
        const std::string data = out.substr(0, out.size() - 5) + ".raw";
        const std::string name = data.substr(data.find_last_of('/') + 1);
        write_file(out, nrrd_header(v, "raw", name), {});
        write_file(data, "", v.voxels);
    } else if (ends_with(out, ".nii")) {
        write_file(out, nifti_header(v), v.voxels);
    } else if (ends_with(out, ".nii.gz")) {
        std::string head = nifti_header(v);
        std::vector<char> all(head.begin(), head.end());
        all.insert(all.end(), v.voxels.begin(), v.voxels.end());
        write_file(out, "", gzip(all));
    } else if (ends_with(out, ".h5")) {
        write_hdf5(out, v);
    } else {
        fail("OUT = " + out +
             "; expected a name ending in .nrrd, .gz.nrrd, .nhdr, .nii, .nii.gz or .h5");
    }
}

std::int64_t parse_dim(const char* s) {
    char* end = nullptr;
    long long v = std::strtoll(s, &end, 10);
    if (*s == '\0' || *end != '\0' || v < 1)
        fail(std::string("dim = ") + s + "; expected a positive integer");
    return v;
}

std::array<double, 3> parse_spacing(const std::string& arg) {
    const std::string prefix = "--spacing=";
    if (arg.compare(0, prefix.size(), prefix) != 0) fail(arg + ": expected --spacing=SX,SY,SZ");
    std::array<double, 3> s{};
    const char* p = arg.c_str() + prefix.size();
    for (int a = 0; a < 3; ++a) {
        char* end = nullptr;
        s[static_cast<size_t>(a)] = std::strtod(p, &end);
        if (end == p || !(s[static_cast<size_t>(a)] > 0) || *end != (a < 2 ? ',' : '\0')) {
            fail(arg + ": expected three positive numbers SX,SY,SZ");
        }
        p = end + 1;
    }
    return s;
}

}  // namespace

int main(int argc, char** argv) {
    if (argc != 7 && argc != 8) {
        std::fprintf(
            stderr,
            "usage: %s IN_RAW DIMX DIMY DIMZ TYPE OUT [--spacing=SX,SY,SZ | --no-spacing]\n",
            argv[0]);
        return 2;
    }
    try {
        Volume v;
        v.dims = {parse_dim(argv[2]), parse_dim(argv[3]), parse_dim(argv[4])};
        v.type = argv[5];
        if (argc == 8 && std::string(argv[7]) == "--no-spacing") {
            v.write_spacing = false;
        } else if (argc == 8) {
            v.spacing = parse_spacing(argv[7]);
        }
        v.voxels = read_file(argv[1]);
        const auto expected =
            static_cast<std::size_t>(v.dims[0] * v.dims[1] * v.dims[2]) * type_size(v.type);
        if (v.voxels.size() != expected) {
            fail(std::string(argv[1]) + ": " + std::to_string(v.voxels.size()) +
                 " bytes; expected " + std::to_string(expected) + " for the dims and type given");
        }
        write_volume(argv[6], v);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "tessera_write_volume: %s\n", e.what());
        return 2;
    }
    return 0;
}
