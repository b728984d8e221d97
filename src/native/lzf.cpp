// LZF decompression, liblzf stream format: a control byte c;
//   c < 32: a literal run of c + 1 bytes follows;
//   else:   a back-reference of length (c >> 5) + 2 (length 7 means one more length byte is added),
//           offset ((c & 31) << 8) + next byte + 1 bytes back in the output.
#include <cstring>

#include "cgm.hpp"

namespace freespace {

std::int64_t lzf_decompress(const std::uint8_t* in, std::size_t in_len, std::uint8_t* out, std::size_t out_len) {
    std::size_t ip = 0, op = 0;
    while (ip < in_len) {
        std::size_t ctrl = in[ip++];
        if (ctrl < 32) {
            const std::size_t len = ctrl + 1;
            if (ip + len > in_len || op + len > out_len) return -1;
            std::memcpy(out + op, in + ip, len);
            ip += len;
            op += len;
        } else {
            std::size_t len = ctrl >> 5;
            if (len == 7) {
                if (ip >= in_len) return -1;
                len += in[ip++];
            }
            len += 2;
            if (ip >= in_len) return -1;
            const std::size_t back = ((ctrl & 31) << 8) + in[ip++] + 1;
            if (back > op || op + len > out_len) return -1;
            // Overlapping copy is the point of LZF (runs): byte by byte.
            for (std::size_t k = 0; k < len; ++k, ++op) out[op] = out[op - back];
        }
    }
    return static_cast<std::int64_t>(op);
}

}  // namespace freespace
