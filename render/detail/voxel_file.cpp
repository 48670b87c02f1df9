#include "render/detail/voxel_file.h"

#include "runtime/input_error.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <system_error>
#include <vector>

#include <fmt/format.h>

namespace tessera::render::detail {
namespace {

constexpr bool kHostBigEndian = __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__;
constexpr std::size_t kChunkBytes = std::size_t{1} << 20;

template <typename T>
T load_scalar(const std::byte* p, bool swap) {
    std::byte bytes[sizeof(T)];
    if (swap) {
        std::reverse_copy(p, p + sizeof(T), bytes);
    } else {
        std::memcpy(bytes, p, sizeof(T));
    }
    T value;
    std::memcpy(&value, bytes, sizeof(T));
    return value;
}

// One row of `n` file voxels of type T to float32, scaled if asked.
template <typename T>
void convert_row(const std::byte* src, std::int64_t n, bool swap,
                 const std::optional<LinearScale>& scale, std::byte* dst) {
    for (std::int64_t i = 0; i < n; ++i) {
        T v = load_scalar<T>(src + i * static_cast<std::int64_t>(sizeof(T)), swap);
        float out = scale ? static_cast<float>(static_cast<double>(v) * scale->slope + scale->inter)
                          : static_cast<float>(v);
        std::memcpy(dst + i * 4, &out, 4);
    }
}

void convert_row(FileScalar type, const std::byte* src, std::int64_t n, bool swap,
                 const std::optional<LinearScale>& scale, std::byte* dst) {
    switch (type) {
        case FileScalar::Int8:
            return convert_row<std::int8_t>(src, n, swap, scale, dst);
        case FileScalar::UInt8:
            return convert_row<std::uint8_t>(src, n, swap, scale, dst);
        case FileScalar::Int16:
            return convert_row<std::int16_t>(src, n, swap, scale, dst);
        case FileScalar::UInt16:
            return convert_row<std::uint16_t>(src, n, swap, scale, dst);
        case FileScalar::Int32:
            return convert_row<std::int32_t>(src, n, swap, scale, dst);
        case FileScalar::UInt32:
            return convert_row<std::uint32_t>(src, n, swap, scale, dst);
        case FileScalar::Float32:
            return convert_row<float>(src, n, swap, scale, dst);
        case FileScalar::Float64:
            return convert_row<double>(src, n, swap, scale, dst);
    }
}

UniqueFd create_unlinked_temp_file(const std::string& source, std::string& dir) {
    const char* env = std::getenv("TMPDIR");
    dir = env && *env ? env : "/tmp";
    int fd = ::open(dir.c_str(), O_TMPFILE | O_RDWR | O_CLOEXEC, 0600);
    if (fd < 0) {
        // The file system may not support O_TMPFILE: create a named file and unlink it at once.
        std::string name = dir + "/tessera-inflate-XXXXXX";
        fd = ::mkostemp(name.data(), O_CLOEXEC);
        if (fd >= 0) ::unlink(name.c_str());
    }
    if (fd < 0) {
        throw InputError(
            fmt::format("{}: cannot create a temporary file in {} to inflate the gzip data into: "
                        "{}; set TMPDIR to a writable directory",
                        source, dir, std::strerror(errno)));
    }
    return UniqueFd(fd);
}

void write_all(int fd, const std::byte* src, std::size_t size, const std::string& source,
               const std::string& dir) {
    while (size > 0) {
        ssize_t n = ::write(fd, src, size);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) {
            throw InputError(
                fmt::format("{}: cannot write the inflated gzip data to a temporary file in {}: "
                            "{}; free disk space there or set TMPDIR to another directory",
                            source, dir, std::strerror(errno)));
        }
        src += n;
        size -= static_cast<std::size_t>(n);
    }
}

// Owns a gzFile; gzclose() also closes the descriptor it was opened on.
struct GzCloser {
    void operator()(gzFile_s* gz) const { gzclose(gz); }
};

// gzread() into `dst` until `size` bytes or the end of the stream; returns the bytes read.
std::int64_t gz_read_some(gzFile gz, std::byte* dst, std::size_t size, const std::string& source,
                          std::int64_t inflated_so_far) {
    int n = gzread(gz, dst, static_cast<unsigned>(size));
    if (n < 0) {
        int code = 0;
        const char* what = gzerror(gz, &code);
        throw InputError(
            fmt::format("{}: corrupt or truncated gzip data after {} inflated bytes: {}", source,
                        inflated_so_far, what ? what : "unknown zlib error"));
    }
    return n;
}

}  // namespace

std::string_view to_string(FileScalar type) {
    switch (type) {
        case FileScalar::Int8:
            return "int8";
        case FileScalar::UInt8:
            return "uint8";
        case FileScalar::Int16:
            return "int16";
        case FileScalar::UInt16:
            return "uint16";
        case FileScalar::Int32:
            return "int32";
        case FileScalar::UInt32:
            return "uint32";
        case FileScalar::Float32:
            return "float32";
        case FileScalar::Float64:
            return "float64";
    }
    return "?";
}

std::size_t scalar_size(FileScalar type) {
    switch (type) {
        case FileScalar::Int8:
        case FileScalar::UInt8:
            return 1;
        case FileScalar::Int16:
        case FileScalar::UInt16:
            return 2;
        case FileScalar::Int32:
        case FileScalar::UInt32:
        case FileScalar::Float32:
            return 4;
        case FileScalar::Float64:
            return 8;
    }
    return 0;
}

ScalarType load_type(FileScalar type) {
    switch (type) {
        case FileScalar::UInt8:
            return ScalarType::UInt8;
        case FileScalar::UInt16:
            return ScalarType::UInt16;
        default:
            return ScalarType::Float32;
    }
}

UniqueFd::~UniqueFd() {
    if (fd_ >= 0) ::close(fd_);
}

UniqueFd& UniqueFd::operator=(UniqueFd&& other) noexcept {
    if (this != &other) {
        if (fd_ >= 0) ::close(fd_);
        fd_ = other.release();
    }
    return *this;
}

UniqueFd open_for_reading(const std::string& path) {
    struct stat info {};
    if (::stat(path.c_str(), &info) != 0) {
        throw InputError(
            fmt::format("{}: cannot open volume file: {}", path, std::strerror(errno)));
    }
    if (S_ISDIR(info.st_mode)) {
        throw InputError(fmt::format("{}: is a directory; expected a volume file", path));
    }
    // O_NONBLOCK: opening a FIFO for reading would otherwise block until a writer comes, and
    // the job would hang; the type is checked on the descriptor itself, then the flag cleared.
    int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NONBLOCK);
    if (fd < 0) {
        throw InputError(
            fmt::format("{}: cannot open volume file: {}", path, std::strerror(errno)));
    }
    UniqueFd owned(fd);
    if (::fstat(fd, &info) != 0 || !S_ISREG(info.st_mode)) {
        throw InputError(fmt::format(
            "{}: is not a regular file (a FIFO, device or socket); expected a volume file", path));
    }
    ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
    return owned;
}

std::int64_t file_size(int fd) {
    struct stat info {};
    if (::fstat(fd, &info) != 0) return -1;
    return static_cast<std::int64_t>(info.st_size);
}

void read_exact(int fd, std::byte* dst, std::int64_t size, std::int64_t offset,
                const std::string& source) {
    std::int64_t done = 0;
    while (done < size) {
        ssize_t n = ::pread(fd, dst + done, static_cast<size_t>(size - done),
                            static_cast<off_t>(offset + done));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            throw InputError(
                fmt::format("{}: short read at byte offset {}: {}; the file is truncated or "
                            "changed while reading",
                            source, offset + done, n < 0 ? std::strerror(errno) : "end of file"));
        }
        done += n;
    }
}

void write_exact(int fd, const void* src, std::int64_t size, std::int64_t offset,
                 const std::string& destination) {
    const auto* p = static_cast<const std::byte*>(src);
    std::int64_t done = 0;
    while (done < size) {
        const ssize_t n = ::pwrite(fd, p + done, static_cast<size_t>(size - done),
                                   static_cast<off_t>(offset + done));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            throw InputError(fmt::format("{}: write failed at byte {}: {}", destination,
                                         offset + done,
                                         n < 0 ? std::strerror(errno) : "no progress"));
        }
        done += n;
    }
}

std::unique_ptr<runtime::TempFile> create_temp_file(const std::string& destination) {
    try {
        return std::make_unique<runtime::TempFile>(destination);
    } catch (const std::system_error& e) {
        throw InputError(fmt::format("{}: {}", destination, e.what()));
    }
}

void commit_temp_file(runtime::TempFile& temp, const std::string& destination) {
    if (::fsync(temp.fd()) != 0) {
        throw InputError(fmt::format("{}: fsync failed: {}", temp.path(), std::strerror(errno)));
    }
    try {
        temp.commit();
    } catch (const std::system_error& e) {
        throw InputError(fmt::format("{}: {}", destination, e.what()));
    }
}

std::int64_t data_bytes(const Index3& dims, FileScalar type, const std::string& source) {
    std::int64_t bytes = static_cast<std::int64_t>(scalar_size(type));
    for (int a = 0; a < 3; ++a) {
        if (dims[a] < 1 || __builtin_mul_overflow(bytes, dims[a], &bytes)) {
            throw InputError(
                fmt::format("{}: dims = [{}, {}, {}] of {}; expected positive sizes whose product "
                            "fits in 64 bits",
                            source, dims[0], dims[1], dims[2], to_string(type)));
        }
    }
    return bytes;
}

UniqueFd inflate_to_temp_file(int fd, std::int64_t offset, std::int64_t skip_bytes,
                              std::int64_t expected_bytes, const std::string& source) {
    std::string dir;
    UniqueFd out = create_unlinked_temp_file(source, dir);
    int gz_fd = ::dup(fd);
    if (gz_fd < 0 || ::lseek(gz_fd, static_cast<off_t>(offset), SEEK_SET) < 0) {
        if (gz_fd >= 0) ::close(gz_fd);
        throw InputError(fmt::format("{}: cannot seek to the gzip data at byte {}: {}", source,
                                     offset, std::strerror(errno)));
    }
    std::unique_ptr<gzFile_s, GzCloser> gz(gzdopen(gz_fd, "rb"));
    if (!gz) {
        ::close(gz_fd);
        throw InputError(fmt::format("{}: cannot start inflating the gzip data", source));
    }
    gzbuffer(gz.get(), static_cast<unsigned>(kChunkBytes));
    std::vector<std::byte> chunk(kChunkBytes);
    std::int64_t total = 0;
    if (skip_bytes < 0 || __builtin_add_overflow(skip_bytes, expected_bytes, &total)) {
        throw InputError(fmt::format(
            "{}: {} bytes to skip in the gzip data; expected 0 up to 2^63 less the {} bytes of "
            "voxels",
            source, skip_bytes, expected_bytes));
    }
    std::int64_t inflated = 0;
    while (inflated < total) {
        auto want = static_cast<std::size_t>(std::min<std::int64_t>(total - inflated, kChunkBytes));
        std::int64_t n = gz_read_some(gz.get(), chunk.data(), want, source, inflated);
        if (inflated == 0 && gzdirect(gz.get())) {
            throw InputError(fmt::format(
                "{}: the data at byte offset {} is not a gzip stream (no gzip magic number)",
                source, offset));
        }
        if (n == 0) break;
        std::int64_t keep_from = std::clamp<std::int64_t>(skip_bytes - inflated, 0, n);
        write_all(out.get(), chunk.data() + keep_from, static_cast<std::size_t>(n - keep_from),
                  source, dir);
        inflated += n;
    }
    int code = Z_OK;
    gzerror(gz.get(), &code);
    if (inflated < total && code == Z_BUF_ERROR) {
        throw InputError(
            fmt::format("{}: the gzip stream is truncated: it ends after {} inflated bytes; "
                        "expected {} ({} skipped + {} of voxels)",
                        source, inflated, total, skip_bytes, expected_bytes));
    }
    if (inflated < total) {
        throw InputError(fmt::format(
            "{}: the gzip data inflates to {} bytes; expected {} ({} skipped + {} of voxels): the "
            "file is truncated or its header's sizes do not match the data",
            source, inflated, total, skip_bytes, expected_bytes));
    }
    std::byte extra{};
    if (gz_read_some(gz.get(), &extra, 1, source, inflated) != 0) {
        throw InputError(
            fmt::format("{}: the gzip data inflates to more than {} bytes ({} skipped + {} of "
                        "voxels): the header's sizes do not match the data",
                        source, total, skip_bytes, expected_bytes));
    }
    return out;
}

VoxelFile::VoxelFile(UniqueFd fd, std::string source, VoxelLayout layout,
                     std::string_view offset_what)
    : fd_(std::move(fd)),
      source_(std::move(source)),
      layout_(layout),
      output_type_(layout.scale ? ScalarType::Float32 : load_type(layout.type)) {
    const std::int64_t voxels = data_bytes(layout_.dims, layout_.type, source_);
    const std::int64_t actual = file_size(fd_.get());
    std::int64_t expected = 0;
    // A header's offset can be any integer (a NIfTI vox_offset near 2^63: found by fuzzing).
    if (layout_.offset < 0 || __builtin_add_overflow(layout_.offset, voxels, &expected)) {
        throw InputError(fmt::format(
            "{}: {} {}; expected 0 up to the file's {} bytes less the {} bytes of voxels", source_,
            offset_what, layout_.offset, actual, voxels));
    }
    if (actual != expected) {
        const std::string offset =
            layout_.offset ? fmt::format("{} {} + ", layout_.offset, offset_what) : std::string();
        throw InputError(fmt::format(
            "{}: file size is {} bytes; expected {} = {}{}x{}x{} voxels x {} bytes ({})", source_,
            actual, expected, offset, layout_.dims[0], layout_.dims[1], layout_.dims[2],
            scalar_size(layout_.type), to_string(layout_.type)));
    }
}

BlockData VoxelFile::load_block(const BlockExtent& extent) const {
    BlockData block = allocate_block(extent, output_type_);
    const auto file_voxel = static_cast<std::int64_t>(scalar_size(layout_.type));
    const auto out_voxel = static_cast<std::int64_t>(render::scalar_size(output_type_));
    const bool swap = file_voxel > 1 && layout_.big_endian != kHostBigEndian;
    const bool as_is = !layout_.scale &&
                       (layout_.type == FileScalar::UInt8 || layout_.type == FileScalar::UInt16 ||
                        layout_.type == FileScalar::Float32);
    const Index3& dims = layout_.dims;
    const Index3 d = extent.voxel_dims();
    std::byte* out = block.storage->data();
    // One pread per z-slice of the block's rows read at full width: the rows voxel_lo[1] ..
    // voxel_hi[1] are contiguous in the file then, which costs a few times more bytes than the
    // block's own rows but far fewer system calls (the page cache makes bytes cheap, syscalls
    // are not).
    const std::int64_t file_row_bytes = dims[0] * file_voxel;
    std::vector<std::byte> slice(static_cast<size_t>(d[1] * file_row_bytes));
    for (std::int64_t k = 0; k < d[2]; ++k) {
        std::int64_t voxel = dims[0] * (extent.voxel_lo[1] + dims[1] * (extent.voxel_lo[2] + k));
        read_exact(fd_.get(), slice.data(), static_cast<std::int64_t>(slice.size()),
                   layout_.offset + voxel * file_voxel, source_);
        for (std::int64_t j = 0; j < d[1]; ++j) {
            const std::byte* src =
                slice.data() + j * file_row_bytes + extent.voxel_lo[0] * file_voxel;
            std::byte* dst = out + (j + d[1] * k) * d[0] * out_voxel;
            if (as_is) {
                std::memcpy(dst, src, static_cast<size_t>(d[0] * file_voxel));
                for (std::int64_t i = 0; swap && i < d[0]; ++i) {
                    std::reverse(dst + i * file_voxel, dst + (i + 1) * file_voxel);
                }
            } else {
                convert_row(layout_.type, src, d[0], swap, layout_.scale, dst);
            }
        }
    }
    compute_value_ranges(block);
    return block;
}

}  // namespace tessera::render::detail
