"""The HTTP layer: routes, authorisation, admission gates, caching of replies, headers, body limits.

Everything here knows about requests and responses; nothing here computes a result (that is
``service.analysis``) or defines a wire shape (that is ``service.schemas``).
"""
