/* Atomic files of the Linux port (linux_store.h). */
#define _GNU_SOURCE
#include "linux_store.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <sys/stat.h>
#include <unistd.h>

int linux_store_write(const char *dir, const char *name, const void *data, size_t n,
                      unsigned mode)
{
    char path[4096], tmp[4096];
    const unsigned char *p = (const unsigned char *)data;
    int fd, dfd, ok = 1;
    if (snprintf(path, sizeof path, "%s/%s", dir, name) >= (int)sizeof path ||
        snprintf(tmp, sizeof tmp, "%s/.%s.tmp", dir, name) >= (int)sizeof tmp) {
        errno = ENAMETOOLONG;
        return -1;
    }
    fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, (mode_t)mode);
    if (fd < 0) {
        return -1;
    }
    while (ok && n > 0u) {
        ssize_t k = write(fd, p, n);
        if (k < 0 && errno == EINTR) {
            continue;
        }
        ok = k > 0;
        if (ok) {
            p += k;
            n -= (size_t)k;
        }
    }
    ok = ok && fsync(fd) == 0; /* the data on disk before the name points at it */
    ok = close(fd) == 0 && ok;
    if (!ok || rename(tmp, path) != 0) {
        (void)unlink(tmp);
        return -1;
    }
    dfd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd >= 0) { /* the rename itself on disk */
        (void)fsync(dfd);
        (void)close(dfd);
    }
    return 0;
}

long linux_store_read(const char *dir, const char *name, void *buf, size_t cap)
{
    char path[4096];
    long total = 0;
    int fd;
    if (snprintf(path, sizeof path, "%s/%s", dir, name) >= (int)sizeof path) {
        return -1;
    }
    fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        return errno == ENOENT ? 0 : -1;
    }
    while ((size_t)total < cap) {
        ssize_t k = read(fd, (char *)buf + total, cap - (size_t)total);
        if (k < 0 && errno == EINTR) {
            continue;
        }
        if (k <= 0) {
            break;
        }
        total += k;
    }
    (void)close(fd);
    return total;
}
