#include "render/nifti_volume.h"

#include "render/detail/voxel_file.h"
#include "runtime/input_error.h"

#include <nifti2_io.h>
#include <zlib.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <vector>

#include <fmt/format.h>

namespace tessera::render {
namespace {

using detail::FileScalar;

// nifti_image::byteorder of big-endian data (nifti2_io.h defines MSB_FIRST only for itself).
constexpr int kMsbFirst = 2;

struct NiftiImageFree {
    void operator()(nifti_image* nim) const { nifti_image_free(nim); }
};
using NiftiImagePtr = std::unique_ptr<nifti_image, NiftiImageFree>;

// nifticlib keeps global options (the debug level), so header reads are serialized.
std::mutex& nifti_mutex() {
    static std::mutex mutex;
    return mutex;
}

template <typename T>
double native(T value, bool swap) {
    if (swap) {
        auto* bytes = reinterpret_cast<std::uint8_t*>(&value);
        std::reverse(bytes, bytes + sizeof(T));
    }
    return static_cast<double>(value);
}

// pixdim[1..3] as stored in the header: nifti_image has them with 0 and non-finite values
// replaced by 1, which would hide a broken header.
std::array<double, 3> stored_pixdim(const std::string& path) {
    int version = 0;
    std::unique_ptr<void, void (*)(void*)> raw(nifti_read_header(path.c_str(), &version, 0),
                                               std::free);
    std::array<double, 3> pixdim{0, 0, 0};
    if (raw && version == 1) {
        const auto* h = static_cast<const nifti_1_header*>(raw.get());
        for (std::size_t a = 0; a < 3; ++a)
            pixdim[a] = native(h->pixdim[a + 1], h->sizeof_hdr != 348);
    } else if (raw && version == 2) {
        const auto* h = static_cast<const nifti_2_header*>(raw.get());
        for (std::size_t a = 0; a < 3; ++a)
            pixdim[a] = native(h->pixdim[a + 1], h->sizeof_hdr != 540);
    }
    return pixdim;
}

std::optional<FileScalar> file_scalar(int datatype) {
    switch (datatype) {
        case DT_INT8:
            return FileScalar::Int8;
        case DT_UINT8:
            return FileScalar::UInt8;
        case DT_INT16:
            return FileScalar::Int16;
        case DT_UINT16:
            return FileScalar::UInt16;
        case DT_INT32:
            return FileScalar::Int32;
        case DT_UINT32:
            return FileScalar::UInt32;
        case DT_FLOAT32:
            return FileScalar::Float32;
        case DT_FLOAT64:
            return FileScalar::Float64;
        default:
            return std::nullopt;
    }
}

InputError unsupported_datatype(const std::string& path, int datatype) {
    return InputError(fmt::format(
        "{}: datatype = {} ({}); expected uint8, int8, uint16, int16, uint32, int32, float32 "
        "or float64 (complex, RGB, 64-bit integer and 128-bit float images are not read)",
        path, datatype, nifti_datatype_string(datatype)));
}

// dim[0] and the datatype, read from the raw header before nifticlib converts it: Debian 12's
// nifticlib 3.0.1 overruns its stack (stack smashing, SIGSEGV) converting a NIfTI-2 header with
// dim[0] > 7 (it fixes up dim[2..dim[0]] in an array of 8) or a datatype it does not know (found
// by fuzzing, tests/fuzz/regressions/nifti). Read through zlib, which reads .gz and plain files
// alike. A file too short or without a NIfTI sizeof_hdr is left for nifticlib to refuse.
void check_header_first(const std::string& path) {
    // The file nifticlib will take the header from: `path`, or the .hdr of an .img pair.
    const std::unique_ptr<char, void (*)(void*)> header(nifti_findhdrname(path.c_str()), std::free);
    if (!header) return;
    const std::unique_ptr<gzFile_s, int (*)(gzFile)> file(gzopen(header.get(), "rb"), gzclose);
    if (!file) return;
    std::array<unsigned char, 544> b{};
    const int n = gzread(file.get(), b.data(), static_cast<unsigned>(b.size()));
    auto get = [](auto v, const unsigned char* at, bool swap) {
        std::memcpy(&v, at, sizeof v);
        if (swap) {
            auto* bytes = reinterpret_cast<unsigned char*>(&v);
            std::reverse(bytes, bytes + sizeof v);
        }
        return v;
    };
    if (n < 4) return;
    for (bool swap : {false, true}) {
        const std::int32_t sizeof_hdr = get(std::int32_t{}, b.data(), swap);
        const bool v1 = sizeof_hdr == 348, v2 = sizeof_hdr == 540;
        if ((!v1 && !v2) || n < sizeof_hdr) continue;
        const std::int64_t rank = v1 ? get(std::int16_t{}, b.data() + 40, swap)
                                     : get(std::int64_t{}, b.data() + 16, swap);
        const bool pair = header.get() != path;
        const std::string where =
            pair ? fmt::format("{} (header of {})", header.get(), path) : path;
        if (rank < 1 || rank > 7) {  // 1..7: check_dims below names every dim
            throw InputError(fmt::format(
                "{}: dim[0] = {}; expected a 3D image (dim[0] = 3, or 4 with dim[4] = 1)", where,
                rank));
        }
        const int datatype = get(std::int16_t{}, b.data() + (v1 ? 70 : 12), swap);
        if (!file_scalar(datatype)) throw unsupported_datatype(where, datatype);

        // Extensions (the 4 bytes after the header say whether there are any). nifticlib
        // allocates each extension's claimed size, bounded only by vox_offset, which the header
        // also claims: a 600-byte file made it allocate 541 MB (found by fuzzing). Each claimed
        // extension must be in the file: read through, in 64 KiB pieces.
        const std::size_t ext_at = v1 ? 348 : 540;
        if (n < static_cast<int>(ext_at) + 4 || b[ext_at] == 0) return;
        std::int64_t end = std::numeric_limits<std::int64_t>::max();  // a pair: the .hdr's end
        if (!pair) {
            if (v1) {
                const float offset = get(float{}, b.data() + 108, swap);
                if (offset >= 0 && offset < 9e18f) end = static_cast<std::int64_t>(offset);
            } else {
                end = get(std::int64_t{}, b.data() + 168, swap);
            }
        }
        std::int64_t at = static_cast<std::int64_t>(ext_at) + 4;
        if (gzseek(file.get(), at, SEEK_SET) != at) return;
        std::vector<unsigned char> piece(65536);
        while (end > at && end - at >= 16) {  // a negative vox_offset: none (found by fuzzing)
            unsigned char e[8];
            if (gzread(file.get(), e, 8) != 8) return;
            const std::int32_t esize = get(std::int32_t{}, e, swap);
            if (esize < 16 || esize > end - at) return;  // where nifticlib stops reading them
            for (std::int64_t left = esize - 8; left > 0;) {
                const int got = gzread(file.get(), piece.data(),
                                       static_cast<unsigned>(std::min<std::int64_t>(left, 65536)));
                if (got <= 0) {
                    throw InputError(fmt::format(
                        "{}: the header extension at byte {} claims {} bytes, past the end of the "
                        "file; expected extensions within the file",
                        where, at, esize));
                }
                left -= got;
            }
            at += esize;
        }
        return;
    }
}

struct Header {
    NiftiImagePtr image;
    std::array<double, 3> pixdim;
};

Header read_header(const std::string& path) {
    std::lock_guard<std::mutex> lock(nifti_mutex());
    // Level 0 keeps nifticlib from printing to stderr (library code never does); the errors it
    // would print are reported below as an InputError instead.
    nifti_set_debug_level(0);
    check_header_first(path);
    NiftiImagePtr nim(nifti_image_read(path.c_str(), 0));
    if (!nim) {
        throw InputError(
            fmt::format("{}: not a readable NIfTI-1 or NIfTI-2 file (nifticlib cannot parse its "
                        "header); expected a .nii or .nii.gz file",
                        path));
    }
    return {std::move(nim), stored_pixdim(path)};
}

void check_dims(const nifti_image& nim, const std::string& path) {
    const auto* d = nim.dim;
    const bool ok = d[0] == 3 || (d[0] == 4 && d[4] == 1);
    if (!ok) {
        std::string dims = fmt::format("{}", d[0]);
        for (std::int64_t i = 1; i <= d[0] && i < 8; ++i) dims += fmt::format(", {}", d[i]);
        throw InputError(
            fmt::format("{}: dim = [{}]; expected a 3D image (dim[0] = 3, or 4 with dim[4] = 1): "
                        "2D images, time series and vector or multi-component images are not read",
                        path, dims));
    }
}

Vec3 spacing_of(const std::array<double, 3>& pixdim, const std::string& path) {
    Vec3 spacing;
    for (int a = 0; a < 3; ++a) {
        double p = pixdim[static_cast<std::size_t>(a)];
        if (!std::isfinite(p) || p == 0) {
            throw InputError(fmt::format(
                "{}: pixdim[{}] = {}; expected a finite, non-zero voxel spacing", path, a + 1, p));
        }
        spacing[a] = std::abs(p);
    }
    return spacing;
}

}  // namespace

NiftiVolume::NiftiVolume(std::string path) : path_(std::move(path)) {
    // Our own open first, for the same missing-file and directory messages as every reader.
    detail::open_for_reading(path_);
    Header header = read_header(path_);
    const NiftiImagePtr& nim = header.image;
    if (nim->nifti_type == NIFTI_FTYPE_ANALYZE || nim->nifti_type == NIFTI_FTYPE_ASCII) {
        throw InputError(
            fmt::format("{}: is an {} file; expected NIfTI-1 or NIfTI-2", path_,
                        nim->nifti_type == NIFTI_FTYPE_ANALYZE ? "ANALYZE 7.5" : "ASCII NIfTI"));
    }
    check_dims(*nim, path_);
    auto type = file_scalar(nim->datatype);
    if (!type) throw unsupported_datatype(path_, nim->datatype);
    // nifticlib reads a non-finite scl_slope or scl_inter as 0: a NaN slope means no scaling, as
    // in nibabel.
    const double slope = nim->scl_slope;
    const double inter = nim->scl_inter;
    is_scaled_ = slope != 0 && !(slope == 1 && inter == 0);

    desc_.dims = {nim->dim[1], nim->dim[2], nim->dim[3]};
    desc_.spacing = spacing_of(header.pixdim, path_);
    desc_.type = is_scaled_ ? ScalarType::Float32 : detail::load_type(*type);
    validate(desc_, path_);

    // The voxels are in iname (the .nii itself, or the .img of a pair) from iname_offset on.
    const std::string image = nim->iname ? nim->iname : path_;
    const std::string source =
        image == path_ ? path_ : fmt::format("{} (image of {})", image, path_);
    detail::VoxelLayout layout{desc_.dims, *type, nim->byteorder == kMsbFirst, 0, std::nullopt};
    if (is_scaled_) layout.scale = detail::LinearScale{slope, inter};
    detail::UniqueFd fd = detail::open_for_reading(image);
    if (nifti_is_gzfile(image.c_str())) {
        const std::int64_t bytes = detail::data_bytes(desc_.dims, *type, source);
        detail::UniqueFd inflated =
            detail::inflate_to_temp_file(fd.get(), 0, nim->iname_offset, bytes, source);
        file_ = std::make_unique<detail::VoxelFile>(std::move(inflated), source + " (inflated)",
                                                    layout, "skipped bytes");
    } else {
        layout.offset = nim->iname_offset;
        file_ = std::make_unique<detail::VoxelFile>(std::move(fd), source, layout,
                                                    "bytes before the voxels (vox_offset)");
    }
}

NiftiVolume::~NiftiVolume() = default;

BlockData NiftiVolume::load_block(const BlockExtent& extent) const {
    return file_->load_block(extent);
}

}  // namespace tessera::render
