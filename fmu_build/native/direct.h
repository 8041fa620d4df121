/* The loader's instance record and its direct access (direct.c): what loader.c instantiates through.
 *
 * The host's component is an HsiInstance whose first field is pythonfmu's component: the forwarding
 * trampolines of loader.c load it from there, and direct.c serves getReal/setReal of vector elements and
 * doStep without pythonfmu (components/fmus/access.py says what the slave shares).
 */
#ifndef HSI_DIRECT_H
#define HSI_DIRECT_H

typedef struct HsiInstance HsiInstance;

/* Before pythonfmu instantiates: a new record, and the slot in which the slave offers its direct access
 * (NULL when out of memory). */
HsiInstance *hsi_begin(void);

/* After: the record, now the host's component, or NULL (the record freed) when pythonfmu's is NULL. */
void *hsi_end(HsiInstance *in, void *component);

#endif
